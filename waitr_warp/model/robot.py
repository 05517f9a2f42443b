"""The robot description (one source of truth) and the WAITR extended arm built from it.

The description lives in a TOML file (``waitr_warp/data/kinova_gen3.toml`` by default). From it,
:func:`waitr_warp.model.pinocchio_model.build_model` makes the Pinocchio model and
:func:`waitr_warp.model.mjcf.world_mjcf` makes the MuJoCo MJCF, so the two cannot drift.

The *extended arm* (WAITR Sec. III-A) appends the object as body ``n_q + 1`` on a fixed joint whose
frame is the contact frame (origin at p_CoM on the contact plane, z along the contact normal): the
reaction through that joint is the contact wrench w_o.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from waitr_warp.errors import InputError
from waitr_warp.model.objects import ObjectSpec, TraySpec
from waitr_warp.model.spatial import (
    combine_bodies,
    inertia_matrix,
    inertia_six,
    is_physical_inertia,
    matrix_to_rpy,
    quat_to_matrix,
    rpy_to_matrix,
)

DATA = Path(__file__).resolve().parents[1] / "data"
DEFAULT_ROBOT = DATA / "kinova_gen3.toml"


@dataclass(frozen=True)
class Capsule:
    """Collision capsule: the segment a -> b in the link frame [m] swept by a ball of ``radius`` [m]."""

    a: np.ndarray
    b: np.ndarray
    radius: float
    kind: str = "capsule"  # "capsule", or "cylinder" (flat ends; ``kind = "cylinder"`` in the TOML table)


@dataclass(frozen=True)
class CollisionBox:
    """Collision box fixed to a body: centre (3,) and full side lengths size (3,) in the body frame [m].

    The one description from which the MuJoCo collision geom (:mod:`waitr_warp.model.mjcf`) and the
    planner's occupancy volume (:func:`waitr_warp.reachability.reach.make_model`) are both built.
    """

    center: np.ndarray
    size: np.ndarray

    @property
    def half(self) -> np.ndarray:
        return 0.5 * np.asarray(self.size, float)


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint (about its own z) and the link it moves.

    Attributes:
        name, child: joint and child-link names.
        xyz, rpy: child frame in the parent frame at q = 0 [m], [rad].
        lower, upper: position limits [rad] (-inf, inf for continuous joints).
        velocity_limit [rad/s], torque_limit [N m], armature (reflected rotor inertia) [kg m^2].
        mass [kg], com (3,) [m] in the child frame, inertia six entries about the COM [kg m^2].
    """

    name: str
    child: str
    xyz: np.ndarray
    rpy: np.ndarray
    lower: float
    upper: float
    velocity_limit: float
    torque_limit: float
    armature: float
    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @property
    def continuous(self) -> bool:
        return not (math.isfinite(self.lower) and math.isfinite(self.upper))

    #: (3, 3) rotation of this frame in the source's (URDF) link frame: identity unless the joint was
    #: given with ``axis`` (see :func:`robot_from_dict`); a point p_urdf of the link is R^T p_urdf here.
    axis_R: np.ndarray = field(default_factory=lambda: np.eye(3))


@dataclass(frozen=True)
class FixedBody:
    """A rigid body fixed to a link: pose in the parent frame, inertials in its own frame."""

    name: str
    parent: str
    xyz: np.ndarray
    rpy: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class RobotDescription:
    """A serial arm of revolute joints, its collision capsules and the lumped gripper.

    ``gripper_box`` is the gripper's collision box in the gripper frame (``gripper.xyz/rpy`` in the
    last link): a MuJoCo collision geom of the last link and an occupancy volume of the planner.
    """

    name: str
    gravity: float
    base: FixedBody
    base_capsule: Capsule
    joints: tuple
    capsules: tuple  # one Capsule per moving link, in joint order
    gripper: FixedBody
    gripper_box: CollisionBox | None
    source: str = "<api>"

    @property
    def n_q(self) -> int:
        return len(self.joints)


# --------------------------------------------------------------------------------------------------
# Loading with validation


def _vec(src, d, key, n, where, default=None):
    if key not in d:
        if default is not None:
            return np.asarray(default, float)
        raise InputError(src, f"{where}.{key}", None, "missing")
    v = d[key]
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise InputError(src, f"{where}.{key}", v, f"expected a list of {n} numbers")
    try:
        arr = np.asarray(v, float)
    except (TypeError, ValueError):
        raise InputError(src, f"{where}.{key}", v, "expected numbers") from None
    if not np.all(np.isfinite(arr)):
        raise InputError(src, f"{where}.{key}", v, "must be finite")
    return arr


def _num(src, d, key, where, default=None, positive=False, nonneg=False):
    if key not in d:
        if default is not None:
            return float(default)
        raise InputError(src, f"{where}.{key}", None, "missing")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(src, f"{where}.{key}", v, "expected a finite number")
    if positive and v <= 0:
        raise InputError(src, f"{where}.{key}", v, "must be > 0")
    if nonneg and v < 0:
        raise InputError(src, f"{where}.{key}", v, "must be >= 0")
    return float(v)


def _inertia(src, d, where):
    if "principal_inertia" in d:  # MuJoCo form: principal moments + principal-axes quaternion (w x y z)
        moments = _vec(src, d, "principal_inertia", 3, where)
        R = quat_to_matrix(_quat(src, d, "principal_quat", where))
        six = inertia_six(R @ np.diag(moments) @ R.T)
        if not is_physical_inertia(inertia_matrix(six), tol=1e-12):
            raise InputError(src, f"{where}.principal_inertia", list(moments), "not physical")
        return six
    six = _vec(src, d, "inertia", 6, where)
    if not is_physical_inertia(inertia_matrix(six), tol=1e-12):
        raise InputError(src, f"{where}.inertia", list(six), "not positive semi-definite / physical")
    return six


def _quat(src, d, key, where):
    qv = _vec(src, d, key, 4, where)
    if not 0.9 < np.linalg.norm(qv) < 1.1:
        raise InputError(src, f"{where}.{key}", list(qv), "not a unit quaternion (w x y z)")
    return qv


def _orientation(src, d, where, default=None):
    """Frame orientation as rpy [rad]: from ``rpy`` or from a quaternion ``quat`` (w x y z, MuJoCo's form)."""
    if "quat" in d:
        if "rpy" in d:
            raise InputError(src, f"{where}.quat", d["quat"], "give either rpy or quat, not both")
        return matrix_to_rpy(quat_to_matrix(_quat(src, d, "quat", where)))
    return _vec(src, d, "rpy", 3, where, default=default)


def _capsule(src, d, where) -> Capsule:
    if not isinstance(d, dict):
        raise InputError(src, where, d, "expected a table {a, b, radius}")
    kind = d.get("kind", "capsule")
    if kind not in ("capsule", "cylinder"):
        raise InputError(src, f"{where}.kind", kind, "expected 'capsule' or 'cylinder'")
    return Capsule(_vec(src, d, "a", 3, where), _vec(src, d, "b", 3, where), _num(src, d, "radius", where, positive=True), kind)


def _box(src, d, where) -> CollisionBox:
    if not isinstance(d, dict):
        raise InputError(src, where, d, "expected a table {center, size}")
    size = _vec(src, d, "size", 3, where)
    if not np.all(size > 0):
        raise InputError(src, f"{where}.size", list(size), "every side must be > 0")
    return CollisionBox(_vec(src, d, "center", 3, where), size)


def _fixed(src, d, where, parent=None, massless_ok=False) -> FixedBody:
    return FixedBody(
        name=str(d.get("name", where)),
        parent=str(d.get("parent", parent or "")),
        xyz=_vec(src, d, "xyz", 3, where, default=(0, 0, 0)),
        rpy=_orientation(src, d, where, default=(0, 0, 0)),
        mass=_num(src, d, "mass", where, positive=not massless_ok, nonneg=massless_ok),
        com=_vec(src, d, "com", 3, where),
        inertia=_inertia(src, d, where),
    )


def robot_from_dict(d: dict, source: str = "<api>") -> RobotDescription:
    """Validate a parsed robot TOML table and build the description (errors name field and value)."""
    joints = []
    if not isinstance(d.get("joints"), list) or not d["joints"]:
        raise InputError(source, "joints", d.get("joints"), "expected a non-empty array of tables")
    for i, jd in enumerate(d["joints"]):
        w = f"joints[{i}]"
        if not isinstance(jd, dict):
            raise InputError(source, w, jd, "expected a table [[joints]]")
        lower = _num(source, jd, "lower", w, default=-math.inf) if "lower" in jd else -math.inf
        upper = _num(source, jd, "upper", w, default=math.inf) if "upper" in jd else math.inf
        if lower >= upper:
            raise InputError(source, f"{w}.lower", lower, f"must be below upper = {upper}")
        joints.append(
            JointSpec(
                name=str(jd.get("name", f"joint_{i + 1}")),
                child=str(jd.get("child", f"link_{i + 1}")),
                xyz=_vec(source, jd, "xyz", 3, w),
                rpy=_orientation(source, jd, w),
                lower=lower,
                upper=upper,
                velocity_limit=_num(source, jd, "velocity_limit", w, positive=True),
                torque_limit=_num(source, jd, "torque_limit", w, positive=True),
                armature=_num(source, jd, "armature", w, default=0.0, nonneg=True),
                mass=_num(source, jd, "mass", w, positive=True),
                com=_vec(source, jd, "com", 3, w),
                inertia=_inertia(source, jd, w),
            )
        )
    if len(joints) > 7:
        raise InputError(source, "joints", len(joints), "at most 7 joints (one PZ factor per joint)")
    axes = [_axis(source, jd, f"joints[{i}]") for i, jd in enumerate(d["joints"])]
    urdf = any("axis" in jd for jd in d["joints"])
    if urdf:
        joints = _about_z(joints, axes)
    caps = d.get("capsules", {})
    if not isinstance(caps, dict):
        raise InputError(source, "capsules", caps, "expected a table [capsules]")
    capsules = []
    for j in joints:
        if j.child not in caps:
            raise InputError(source, f"capsules.{j.child}", None, "missing collision capsule")
        c = _capsule(source, caps[j.child], f"capsules.{j.child}")
        if urdf:  # given in the URDF link frame
            c = Capsule(j.axis_R.T @ c.a, j.axis_R.T @ c.b, c.radius, c.kind)
        capsules.append(c)
    base = d.get("base")
    if not isinstance(base, dict):
        raise InputError(source, "base", base, "missing [base] table")
    grip = d.get("gripper")
    if not isinstance(grip, dict):
        raise InputError(source, "gripper", grip, "missing [gripper] table")
    gripper = _fixed(source, grip, "gripper", parent=joints[-1].child, massless_ok=True)
    if urdf:  # the gripper's pose was given in the last URDF link frame
        Ra = joints[-1].axis_R
        gripper = replace(gripper, xyz=Ra.T @ gripper.xyz, rpy=matrix_to_rpy(Ra.T @ rpy_to_matrix(gripper.rpy)))
    return RobotDescription(
        name=str(d.get("name", "robot")),
        gravity=_num(source, d, "gravity", "robot", default=9.81, positive=True),
        base=_fixed(source, base, "base"),
        base_capsule=_capsule(source, base.get("capsule"), "base.capsule"),
        joints=tuple(joints),
        capsules=tuple(capsules),
        gripper=gripper,
        gripper_box=_box(source, grip["collision"], "gripper.collision") if "collision" in grip else None,
        source=source,
    )


def _axis(src, d, where) -> np.ndarray:
    """A joint's rotation axis in its URDF child frame (unit; default z)."""
    if "axis" not in d:
        return np.array([0.0, 0.0, 1.0])
    a = _vec(src, d, "axis", 3, where)
    n = np.linalg.norm(a)
    if n < 1e-9:
        raise InputError(src, f"{where}.axis", list(a), "must be a non-zero vector")
    return a / n


def axis_frame(axis) -> np.ndarray:
    """(3, 3) rotation R with R e_z = axis (unit), the identity for the z axis: the columns of a frame
    whose z is the joint axis, written in the URDF link frame."""
    z = np.asarray(axis, float) / np.linalg.norm(axis)
    if np.allclose(z, [0.0, 0.0, 1.0], atol=1e-15):
        return np.eye(3)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - (ref @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _about_z(joints, axes) -> list:
    """URDF joints (origin xyz/rpy in the parent link frame, rotation about ``axis``) rewritten in this
    package's convention (every joint about its own z): frame j is URDF link j rotated by
    Ra_j = axis_frame(axis_j), so its origin in frame j-1 is Ra_{j-1}^T xyz, its orientation
    Ra_{j-1}^T R(rpy) Ra_j, and the link's COM and inertia turn by Ra_j^T. The same rigid motions,
    so Pinocchio, MuJoCo and the PZ kernels see the URDF arm exactly (tests/test_armtd.py)."""
    out, Rp = [], np.eye(3)
    for j, a in zip(joints, axes):
        Ra = axis_frame(a)
        rpy = matrix_to_rpy(Rp.T @ rpy_to_matrix(j.rpy) @ Ra)
        inertia = inertia_six(Ra.T @ inertia_matrix(j.inertia) @ Ra)
        out.append(replace(j, xyz=Rp.T @ j.xyz, rpy=rpy, com=Ra.T @ j.com, inertia=inertia, axis_R=Ra))
        Rp = Ra
    return out


def load_robot(path: str | Path | None = None) -> RobotDescription:
    """Read a robot description TOML (default: the Kinova Gen3 shipped with the package)."""
    path = Path(path) if path is not None else DEFAULT_ROBOT
    if path.is_dir():
        raise InputError(path, "robot", str(path), "is a folder; expected a robot description .toml file")
    try:
        if path.stat().st_size > 1_000_000:
            raise InputError(path, "robot", str(path), "file too large for a robot description (> 1 MB)")
        d = tomllib.loads(path.read_bytes().decode("utf-8-sig"))
    except FileNotFoundError:
        raise InputError(path, "robot", str(path), "file not found") from None
    except UnicodeDecodeError as e:
        raise InputError(path, "robot", str(path), f"not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise InputError(path, "robot", str(path), f"cannot read: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(path, "<toml>", None, f"not valid TOML: {_one_line(e)}") from None
    return robot_from_dict(d, str(path))


def load_arm(path: str | Path | None = None) -> "ExtendedArm":
    """Robot description plus the optional ``[tray]`` and ``[object]`` tables of the same TOML file.

    A file without those tables gets the default TraySpec / ObjectSpec (the Gen3 WAITR setup). Tray keys:
    size, center, mass, com, inertia, xyz, rpy, contact_xyz; object keys: shape, size, mass, inertia,
    com_height, contact_radius, mu (units as in :mod:`waitr_warp.model.objects`).
    """
    robot = load_robot(path)
    d = tomllib.loads(Path(robot.source).read_bytes().decode("utf-8-sig"))
    src = robot.source
    tray, obj = TraySpec(), ObjectSpec()
    if "tray" in d:
        t = d["tray"]
        if not isinstance(t, dict):
            raise InputError(src, "tray", t, "expected a table [tray]")
        size = _vec(src, t, "size", 3, "tray")
        if np.any(size <= 0):
            raise InputError(src, "tray.size", list(size), "side lengths must be > 0")
        tray = TraySpec(
            size=tuple(size),
            center=tuple(_vec(src, t, "center", 3, "tray")),
            mass=_num(src, t, "mass", "tray", positive=True),
            com=tuple(_vec(src, t, "com", 3, "tray")),
            inertia=tuple(_inertia(src, t, "tray")),
            xyz=tuple(_vec(src, t, "xyz", 3, "tray", default=(0, 0, 0))),
            rpy=tuple(_vec(src, t, "rpy", 3, "tray", default=(0, 0, 0))),
            contact_xyz=tuple(_vec(src, t, "contact_xyz", 3, "tray")),
        )
    if "object" in d:
        o = d["object"]
        if not isinstance(o, dict):
            raise InputError(src, "object", o, "expected a table [object]")
        shape = o.get("shape", "box")
        if shape not in ("box", "cylinder"):
            raise InputError(src, "object.shape", shape, "expected 'box' or 'cylinder'")
        size = _vec(src, o, "size", 3, "object")
        if np.any(size <= 0):
            raise InputError(src, "object.size", list(size), "side lengths must be > 0")
        obj = ObjectSpec(
            shape=shape,
            size=tuple(size),
            mass=_num(src, o, "mass", "object", positive=True),
            inertia=tuple(_inertia(src, o, "object")),
            com_height=_num(src, o, "com_height", "object", positive=True),
            contact_radius=_num(src, o, "contact_radius", "object", positive=True),
            mu=_num(src, o, "mu", "object", positive=True),
        )
    return ExtendedArm(robot, tray, obj)


def _one_line(e) -> str:
    return " ".join(str(e).split())


# --------------------------------------------------------------------------------------------------
# The extended arm


@dataclass(frozen=True)
class InertialParams:
    """Point inertial parameters of the extended arm's moving bodies.

    Body j < n_q is link j + 1 in its joint frame (the last link lumps bracelet, gripper and tray);
    body n_q is the object, in the contact frame.

    Attributes:
        mass: (n_b,) [kg]. com: (n_b, 3) [m]. inertia: (n_b, 3, 3) about the COM [kg m^2].
    """

    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray

    @property
    def n_bodies(self) -> int:
        return int(self.mass.shape[0])


def _homog(xyz, rpy) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rpy_to_matrix(rpy)
    t[:3, 3] = xyz
    return t


def _per_joint(attr: str, doc: str) -> property:
    """A property: the ``attr`` of every joint of ``self.robot``, as an array."""
    return property(lambda self: np.array([getattr(j, attr) for j in self.robot.joints]), doc=doc)


@dataclass
class ExtendedArm:
    """Robot + tray + object, with the fixed transforms and nominal parameters that every model uses.

    Attributes:
        robot, tray, obj: the specs.
        joint_R: (n_q + 1, 3, 3) fixed rotation of frame j in frame j-1 at q_j = 0; the last entry
            places the contact frame (object joint) in the last link's frame.
        joint_p: (n_q + 1, 3) matching translations [m].
        T_link_gripper, T_link_tray, T_link_contact: (4, 4) poses in the last link's frame.
        nominal: InertialParams with n_q + 1 bodies.
    """

    robot: RobotDescription
    tray: TraySpec = field(default_factory=TraySpec)
    obj: ObjectSpec = field(default_factory=ObjectSpec)

    def __post_init__(self):
        r = self.robot
        g = r.gripper
        self.T_link_gripper = _homog(g.xyz, g.rpy)
        self.T_link_tray = self.T_link_gripper @ _homog(self.tray.xyz, self.tray.rpy)
        self.T_link_contact = self.T_link_tray @ _homog(self.tray.contact_xyz, (0, 0, 0))
        self.joint_R = np.stack([rpy_to_matrix(j.rpy) for j in r.joints] + [self.T_link_contact[:3, :3]])
        self.joint_p = np.stack([j.xyz for j in r.joints] + [self.T_link_contact[:3, 3]])
        self.nominal = self._nominal()

    @property
    def n_q(self) -> int:
        return self.robot.n_q

    def gripper_box_in_link(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The gripper's collision box in the last link's frame: rotation (3, 3), centre (3,), half sizes (3,) [m]."""
        T, b = self.T_link_gripper, self.robot.gripper_box
        if b is None:
            why = "missing: the planner's collision volumes need the gripper's collision box"
            raise InputError(self.robot.source, "gripper.collision", None, why)
        return T[:3, :3].copy(), T[:3, :3] @ np.asarray(b.center, float) + T[:3, 3], b.half

    def object_box_in_link(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The object's enclosing box at its nominal pose (resting at the contact frame) in the last
        link's frame: rotation (3, 3), centre (3,), half sizes (3,) [m] (see ``ObjectSpec.box_half``)."""
        T = self.T_link_contact
        return T[:3, :3].copy(), T[:3, :3] @ self.obj.box_center + T[:3, 3], self.obj.box_half

    lower = _per_joint("lower", "(n_q,) position lower limits [rad] (-inf: continuous)")
    upper = _per_joint("upper", "(n_q,) position upper limits [rad] (inf: continuous)")
    velocity_limit = _per_joint("velocity_limit", "(n_q,) velocity limits [rad/s]")
    torque_limit = _per_joint("torque_limit", "(n_q,) torque limits [N m]")
    armature = _per_joint("armature", "(n_q,) reflected rotor inertias [kg m^2]")

    def _nominal(self) -> InertialParams:
        r = self.robot
        masses, coms, inerts = [], [], []
        for j in r.joints[:-1]:
            masses.append(j.mass)
            coms.append(j.com)
            inerts.append(inertia_matrix(j.inertia))
        # last link: bracelet + gripper + tray, all expressed in the bracelet frame
        last = r.joints[-1]
        Tg, Tt = self.T_link_gripper, self.T_link_tray
        g = r.gripper
        parts_m = [last.mass, g.mass, self.tray.mass]
        parts_c = [last.com, Tg[:3, :3] @ g.com + Tg[:3, 3], Tt[:3, :3] @ np.asarray(self.tray.com) + Tt[:3, 3]]
        parts_i = [
            inertia_matrix(last.inertia),
            Tg[:3, :3] @ inertia_matrix(g.inertia) @ Tg[:3, :3].T,
            Tt[:3, :3] @ self.tray.inertia_matrix @ Tt[:3, :3].T,
        ]
        m7, c7, i7 = combine_bodies(parts_m, parts_c, parts_i)
        masses.append(m7)
        coms.append(c7)
        inerts.append(i7)
        masses.append(self.obj.mass)
        coms.append(self.obj.com)
        inerts.append(self.obj.inertia_matrix)
        return InertialParams(np.array(masses), np.array(coms), np.array(inerts))
