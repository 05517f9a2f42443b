"""MuJoCo MJCF generated from the one robot description (the same ExtendedArm Pinocchio is built from).

Bodies: ``link_1 .. link_n`` are named after the joints' child links (``shoulder_link`` ...
``bracelet_link``); body j carries the inertial of ``arm.nominal`` body j (the last one lumps
bracelet + gripper + tray). The tray is a thin box geom on the last link; the object is a free body
(``object_mode="free"``), a body welded at the contact frame (``"welded"``, for model agreement tests)
or absent (``"none"``). Obstacles are static boxes in the world (= robot base) frame.

Contact bit masks (a pair collides when ``contype1 & conaffinity2 or contype2 & conaffinity1``):

=========  =======  ===========  ===========================================
geom       contype  conaffinity  collides with
=========  =======  ===========  ===========================================
arm        1        8            obstacles (link capsules, base capsule, gripper box)
tray       2        8            obstacles (the object through the <pair>)
object     4        8            obstacles (the tray through the <pair>)
obstacle   8        1|2|4        arm, tray, object
=========  =======  ===========  ===========================================

So the arm never touches itself, the tray or the object; the tray-object contact comes only from the
explicit ``<pair>`` whose friction is exactly ``ObjectSpec.mu`` (geom friction would combine as the
max of the two geoms). Static geoms (base capsule, obstacles) never collide with each other: MuJoCo
skips pairs of world-fixed bodies, so base-obstacle overlap must be checked geometrically.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from waitr_warp.model.objects import ObjectSpec, TraySpec
from waitr_warp.model.robot import ExtendedArm, InertialParams

# contact bits (see the module docstring)
BIT_ARM, BIT_TRAY, BIT_OBJECT, BIT_OBSTACLE = 1, 2, 4, 8

# Contact model, shared by the arm world and the slip rig.
# - cone="elliptic": Coulomb's cone is isotropic, so slip starts at |f_t| = mu f_n in every planar
#   direction (the pyramidal cone slips at mu / sqrt(2) along its diagonals).
# - impratio=10: makes friction much stiffer than the normal direction, which removes most of the soft
#   "creep" of MuJoCo's regularised friction below the slip threshold.
# - condim=3 on the tray-object pair: normal + 2D tangential friction only. Sliding, tipping about an
#   edge (box-box contact yields several points over the face, so the normal force can move to one
#   edge and vanish at the other) and unilateral lift-off (normal force >= 0) all stay possible; no
#   torsional/rolling friction that would resist tipping or spinning (condim 4/6) is added.
CONE = "elliptic"
IMPRATIO = 10.0
CONDIM = 3
# - solref / solimp: MuJoCo's defaults for the normal direction (0.1 mm penetration at rest).
# - solreffriction: time constant 2 ms (the smallest MuJoCo allows at a 1 ms step) for the friction
#   rows. MuJoCo's contact acceleration J qdd omits the J' qd term, so on a rotating tray the friction
#   rows see the centripetal acceleration a_c as a steady error and the object creeps at
#   v = a_c / b with b = 2 / (d_max timeconst); the default 20 ms gave 2.2 mm of creep over a 0.5 rad
#   joint-1 swing in 1 s, 2 ms gives 0.1 mm (tests/test_sim_physics.py), onset unchanged.
SOLREF = (0.02, 1.0)  # normal: time constant [s], damping ratio
SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
SOLREF_FRICTION = (0.002, 1.0)  # friction rows: time constant [s], damping ratio
# - noslip_iterations=10: MuJoCo's post-solver that re-solves the friction rows without
#   regularisation. Without it the soft friction lets a resting object creep downhill: on a static
#   tray tilted 5 / 10 / 15 / 20 deg (mu 0.6) it drifts 0.023 / 0.044 / 0.065 / 0.088 mm per 10 s,
#   the same on the slip rig and the arm world, in MuJoCo C and in MuJoCo-Warp, i.e. ~1 mm over a
#   120 s trial. With it: <= 2e-4 mm per 10 s in both (MuJoCo-Warp >= 4.0 implements the noslip
#   solver; put_model rejects it only with the discrete integrator). Slip onset stays at a = mu g
#   (tests/test_sim_physics.py). Measured by tests/test_sim_physics.py::test_static_tilt_*.
NOSLIP_ITERATIONS = 10

OBJECT_MODES = ("free", "welded", "none")


def _f(x) -> str:
    """Floats printed exactly (round trip), joined by spaces."""
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _quat(R) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).ravel())
    return q


def _homog(R, p) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = R
    t[:3, 3] = p
    return t


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    return t


def link_poses(arm: ExtendedArm, q) -> np.ndarray:
    """Forward kinematics of the arm links (numpy, from the same fixed transforms as both models).

    Args:
        q: (n_q,) joint positions [rad].
    Returns:
        (n_q, 4, 4) pose of each link frame (joint j's child) in the base frame.
    """
    q = np.asarray(q, float)
    T = np.eye(4)
    out = []
    for j in range(arm.n_q):
        T = T @ _homog(arm.joint_R[j], arm.joint_p[j]) @ _rz(q[j])
        out.append(T)
    return np.stack(out)


def contact_pose(arm: ExtendedArm, q) -> np.ndarray:
    """(4, 4) pose of the contact frame (origin on the tray surface, z = contact normal) in the base frame."""
    return link_poses(arm, q)[-1] @ arm.T_link_contact


def object_pose(arm: ExtendedArm, q) -> tuple[np.ndarray, np.ndarray]:
    """Pose that puts the free object at rest on the tray at configuration q.

    The object's body frame is the contact frame at q: origin at the centre of the object's bottom
    face, on the contact plane; z along the contact normal.
    Returns:
        pos (3,) [m] and MuJoCo quaternion (w, x, y, z) (4,) in the world frame.
    """
    T = contact_pose(arm, q)
    return T[:3, 3].copy(), _quat(T[:3, :3])


def obstacle_list(obstacles):
    """Accept (center, size) pairs or objects with ``.center``/``.size`` (full side lengths [m])."""
    out = []
    for o in obstacles:
        c, s = (o.center, o.size) if hasattr(o, "center") else o
        out.append((np.asarray(c, float).reshape(3), np.asarray(s, float).reshape(3)))
    return out


def _option_xml(timestep: float, gravity: float) -> str:
    return (
        f'<option timestep="{timestep!r}" gravity="0 0 {-gravity!r}" cone="{CONE}" '
        f'impratio="{IMPRATIO!r}" noslip_iterations="{NOSLIP_ITERATIONS}" integrator="implicitfast"/>'
    )


def _pair_xml(geom1: str, geom2: str, mu: float) -> str:
    # spin/roll entries are unused with condim 3 (kept tiny, MuJoCo clamps at mjMINMU)
    return (
        f'<pair geom1="{geom1}" geom2="{geom2}" condim="{CONDIM}" friction="{mu!r} {mu!r} 0 0 0" '
        f'solref="{_f(SOLREF)}" solimp="{_f(SOLIMP)}" solreffriction="{_f(SOLREF_FRICTION)}"/>'
    )


def _object_geom_xml(obj: ObjectSpec, bits: tuple[int, int], name: str = "object") -> str:
    """Object geom in its body frame (origin at the bottom-face centre, z up), zero mass."""
    h = obj.height
    ct, ca = bits
    common = f'name="{name}" pos="0 0 {h / 2!r}" contype="{ct}" conaffinity="{ca}" rgba="0.9 0.4 0.1 1"'
    if obj.shape == "box":
        return f'<geom type="box" size="{_f(np.asarray(obj.size) / 2)}" {common}/>'
    if obj.shape == "cylinder":
        return f'<geom type="cylinder" size="{obj.size[0] / 2!r} {h / 2!r}" {common}/>'
    raise ValueError(f"object shape {obj.shape!r}: expected 'box' or 'cylinder'")


def _inertial_xml(mass, com, inertia) -> str:
    I = np.asarray(inertia, float)
    six = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    return f'<inertial pos="{_f(com)}" mass="{float(mass)!r}" fullinertia="{_f(six)}"/>'


def _capsule_xml(name, cap, bits) -> str:
    a, b = np.asarray(cap.a, float), np.asarray(cap.b, float)
    ct, ca = bits
    kind = getattr(cap, "kind", "capsule")
    shape = f'type="sphere" pos="{_f(a)}"' if np.linalg.norm(b - a) < 1e-9 else f'type="{kind}" fromto="{_f(a)} {_f(b)}"'
    return (
        f'<geom name="{name}" {shape} size="{cap.radius!r}" contype="{ct}" conaffinity="{ca}" '
        f'group="1" rgba="0.6 0.6 0.7 0.5"/>'
    )


def world_mjcf(
    arm: ExtendedArm,
    obstacles=(),
    q0=None,
    timestep: float = 0.001,
    object_mode: str = "free",
    params: InertialParams | None = None,
) -> str:
    """MJCF of the arm, tray, object and box obstacles.

    Args:
        arm: the extended arm (kinematics, nominal inertials, armature, tray and object specs).
        obstacles: boxes as (center (3,), size (3,)) full side lengths [m] in the base (= world) frame,
            or objects with ``.center`` and ``.size``.
        q0: (n_q,) configuration at which the free object is placed on the tray (zeros when None);
            also the model's ``qpos0`` for the arm.
        timestep: simulation step [s].
        object_mode: "free" (object on a free joint resting on the tray), "welded" (object rigidly
            fixed at the contact frame: matches ``build_model(arm, extended=True)``) or "none".
        params: inertial parameters of the n_q links and the object (``arm.nominal`` when None), e.g.
            "true" parameters drawn inside [Delta] by ``uncertainty.sample_params``.
    Returns:
        The MJCF XML string. Names: joints ``arm.robot.joints[j].name``, actuators ``<joint>_motor``
        (torque, gear 1, unlimited), geoms ``<link>_capsule``, ``base_capsule``, ``gripper``, ``tray``, ``object``,
        ``obstacle_<i>``; sites ``gripper_base``, ``tray``, ``contact``; free joint ``object_free``.
    """
    if object_mode not in OBJECT_MODES:
        raise ValueError(f"object_mode {object_mode!r}: expected one of {OBJECT_MODES}")
    r, n = arm.robot, arm.n_q
    q0 = np.zeros(n) if q0 is None else np.asarray(q0, float)
    nom = arm.nominal if params is None else params
    arm_bits, tray_bits = (BIT_ARM, BIT_OBSTACLE), (BIT_TRAY, BIT_OBSTACLE)
    obj_bits = (BIT_OBJECT, BIT_OBSTACLE)
    x = [
        f'<mujoco model="{r.name}_world">',
        '<compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        _option_xml(timestep, r.gravity),
        '<visual><global offwidth="1280" offheight="960"/></visual>',
        '<default><joint damping="0" armature="0" limited="false"/>'
        '<geom contype="0" conaffinity="0" friction="1 0.005 0.0001"/></default>',
        "<worldbody>",
        '<light pos="0 0 3" dir="0 0 -1" directional="true"/>',
        '<geom name="floor" type="plane" size="2 2 0.01" rgba="0.85 0.85 0.85 1" group="2"/>',
        _capsule_xml("base_capsule", r.base_capsule, arm_bits),
    ]
    for j, spec in enumerate(r.joints):
        x.append(f'<body name="{spec.child}" pos="{_f(arm.joint_p[j])}" quat="{_f(_quat(arm.joint_R[j]))}">')
        x.append(f'<joint name="{spec.name}" type="hinge" axis="0 0 1" armature="{spec.armature!r}"/>')
        x.append(_inertial_xml(nom.mass[j], nom.com[j], nom.inertia[j]))
        x.append(_capsule_xml(f"{spec.child}_capsule", r.capsules[j], arm_bits))
    # last link: frames, the gripper's collision box, the tray plate, optionally the welded object
    for name, T in (("gripper_base", arm.T_link_gripper), ("tray", arm.T_link_tray), ("contact", arm.T_link_contact)):
        x.append(f'<site name="{name}" pos="{_f(T[:3, 3])}" quat="{_f(_quat(T[:3, :3]))}" size="0.005"/>')
    if r.gripper_box is not None:  # a robot description without a gripper box has no gripper geom
        Rg, cg, hg = arm.gripper_box_in_link()
        x.append(
            f'<geom name="gripper" type="box" size="{_f(hg)}" pos="{_f(cg)}" quat="{_f(_quat(Rg))}" '
            f'contype="{arm_bits[0]}" conaffinity="{arm_bits[1]}" rgba="0.2 0.2 0.2 1"/>'
        )
    tray = arm.tray
    Tt = arm.T_link_tray
    x.append(
        f'<geom name="tray" type="box" size="{_f(np.asarray(tray.size) / 2)}" '
        f'pos="{_f(Tt[:3, :3] @ np.asarray(tray.center) + Tt[:3, 3])}" quat="{_f(_quat(Tt[:3, :3]))}" '
        f'contype="{tray_bits[0]}" conaffinity="{tray_bits[1]}" rgba="0.3 0.5 0.8 1"/>'
    )
    if object_mode == "welded":
        Tc = arm.T_link_contact
        x.append(f'<body name="object" pos="{_f(Tc[:3, 3])}" quat="{_f(_quat(Tc[:3, :3]))}">')
        x.append(_inertial_xml(nom.mass[n], nom.com[n], nom.inertia[n]))
        x.append(_object_geom_xml(arm.obj, (0, 0)))
        x.append("</body>")
    x.extend(["</body>"] * n)
    if object_mode == "free":
        pos, quat = object_pose(arm, q0)
        x.append(f'<body name="object" pos="{_f(pos)}" quat="{_f(quat)}">')
        x.append('<freejoint name="object_free"/>')
        x.append(_inertial_xml(nom.mass[n], nom.com[n], nom.inertia[n]))
        x.append(_object_geom_xml(arm.obj, obj_bits))
        x.append("</body>")
    for i, (c, s) in enumerate(obstacle_list(obstacles)):
        x.append(
            f'<geom name="obstacle_{i}" type="box" pos="{_f(c)}" size="{_f(s / 2)}" '
            f'contype="{BIT_OBSTACLE}" conaffinity="{BIT_ARM | BIT_TRAY | BIT_OBJECT}" rgba="0.8 0.2 0.2 0.6"/>'
        )
    x.append("</worldbody>")
    if object_mode == "free":
        x.append(f"<contact>{_pair_xml('tray', 'object', arm.obj.mu)}</contact>")
    x.append("<actuator>")
    for spec in r.joints:
        x.append(f'<motor name="{spec.name}_motor" joint="{spec.name}" gear="1"/>')
    x.append("</actuator>")
    x.append(f'<keyframe><key name="q0" qpos="{_f(list(q0) + _free_qpos(arm, q0, object_mode))}"/></keyframe>')
    x.append("</mujoco>")
    return "\n".join(x)


def _free_qpos(arm, q0, object_mode) -> list:
    if object_mode != "free":
        return []
    pos, quat = object_pose(arm, q0)
    return list(pos) + list(quat)


def world_model(arm: ExtendedArm, *args, **kw) -> mujoco.MjModel:
    """Compiled :func:`world_mjcf` (the same arguments)."""
    return mujoco.MjModel.from_xml_string(world_mjcf(arm, *args, **kw))


# --------------------------------------------------------------------------------------------------
# Slip test rig: a kinematically driven flat tray carrying the object, same contact settings.


@dataclass(frozen=True)
class RigSpec:
    """Parameters of :func:`slip_rig_mjcf`.

    Attributes:
        tray_mass: [kg] of the driven plate (heavy, so the object's reaction barely perturbs it).
        height: plate top surface height above the world origin [m].
        plate_size: side length of the square plate [m] (large, so a sliding object stays on it).
    """

    tray_mass: float = 100.0
    plate_size: float = 2.0
    height: float = 0.5


def slip_rig_mjcf(
    obj: ObjectSpec = ObjectSpec(),
    tray: TraySpec = TraySpec(),
    timestep: float = 0.001,
    gravity: float = 9.81,
    rig: RigSpec = RigSpec(),
) -> str:
    """MJCF of a level plate on x/y/z slide joints (``rig_x``, ``rig_y``, ``rig_z``) with the object on it.

    The plate's top surface is the contact plane (z = ``rig.height`` at rig q = 0); the object's body
    frame starts at the plate centre on that surface. Contact settings are those of :func:`world_mjcf`.
    """
    sx, sy, th = tray.size
    hz = rig.height
    x = [
        '<mujoco model="slip_rig">',
        '<compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        _option_xml(timestep, gravity),
        '<default><joint damping="0" armature="0" limited="false"/><geom contype="0" conaffinity="0"/></default>',
        "<worldbody>",
        f'<body name="plate" pos="0 0 {hz!r}">',
        '<joint name="rig_x" type="slide" axis="1 0 0"/>',
        '<joint name="rig_y" type="slide" axis="0 1 0"/>',
        '<joint name="rig_z" type="slide" axis="0 0 1"/>',
        f'<inertial pos="0 0 0" mass="{rig.tray_mass!r}" diaginertia="1 1 1"/>',
        f'<geom name="tray" type="box" size="{sx / 2!r} {sy / 2!r} {th / 2!r}" pos="0 0 {-th / 2!r}" '
        f'contype="{BIT_TRAY}" conaffinity="{BIT_OBSTACLE}"/>',
        '<site name="contact" pos="0 0 0"/>',
        "</body>",
        f'<body name="object" pos="0 0 {hz!r}">',
        '<freejoint name="object_free"/>',
        _inertial_xml(obj.mass, obj.com, obj.inertia_matrix),
        _object_geom_xml(obj, (BIT_OBJECT, BIT_OBSTACLE)),
        "</body>",
        "</worldbody>",
        f"<contact>{_pair_xml('tray', 'object', obj.mu)}</contact>",
        "</mujoco>",
    ]
    return "\n".join(x)
