"""Shared fixtures: Warp devices (CPU always, CUDA where present), the default extended arm."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import warp as wp  # noqa: E402

wp.config.quiet = True
wp.init()

HAS_CUDA = wp.is_cuda_available()
DEVICES = [
    "cpu",
    pytest.param("cuda:0", marks=pytest.mark.skipif(not HAS_CUDA, reason="no CUDA device on this machine")),
]


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    """Under pytest-xdist (``make test``: ``-n 2``), the controller fills the Warp kernel cache before
    any worker starts (xdist starts them in its own, trylast, ``pytest_sessionstart``), so that on a cold cache
    (a fresh clone, CI) each module compiles once, not once per worker: tests/_warm_kernels.py, its
    groups run as parallel processes. A serial run compiles on first use, as before."""
    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    t = time.perf_counter()
    here = Path(__file__).resolve().parent
    procs = [
        subprocess.Popen(
            [sys.executable, str(here / "_warm_kernels.py"), g], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        for g in ("waitr", "mujoco_warp")
    ]
    outs = []
    for p in procs:  # a cold compile of either group takes ~1 min on 2 cores; a stuck one is cut off
        try:
            outs.append((p, p.communicate(timeout=max(1.0, 900 - (time.perf_counter() - t)))[0]))
        except subprocess.TimeoutExpired:
            p.kill()
            outs.append((p, p.communicate()[0] + "\n(killed after 900 s)"))
    lines = [
        next((ln for ln in o.splitlines() if ln.startswith("warm ")), "?")
        if p.returncode == 0
        else f"kernel warm-up failed (rc {p.returncode}; the workers compile on first use): {o.strip()[-600:]}"
        for p, o in outs
    ]
    msg = f"Warp kernel cache filled in {time.perf_counter() - t:.1f} s ({'; '.join(lines)})"
    tr = config.pluginmanager.get_plugin("terminalreporter")
    tr.write_line(msg) if tr is not None else print(msg)


def pytest_collection_modifyitems(config, items):
    """``make test`` runs ``--dist loadgroup``: the tests of a file that share a module-scoped fixture
    (a planned world, a simulated batch, a study run once) go to one worker, so that the fixture is
    built once, not once per worker; every other test is spread over the workers one by one."""
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        if any(defs and defs[-1].scope in ("module", "class", "package") for defs in info.name2fixturedefs.values()):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


@pytest.fixture(scope="session")
def arm():
    from waitr_warp.model.robot import ExtendedArm, load_robot

    return ExtendedArm(load_robot())


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def assert_arenas_agree(H0, H1, slots=slice(None), rtol=1e-9, atol=1e-12, rtol_bound_flipped=1e-6):
    """Two arena read-backs of the same computation on two devices (CPU and CUDA, float64 both).

    They differ by ulps (FMA contraction, another summation order), and an ulp can flip a tie in
    the truncation order (two terms of equal magnitude: which one goes to the radius) or leave a
    term that cancels to exactly 0.0 on one device only; the key sets of such a slot, and of the
    slots computed from it, then differ although both results are sound. So: slots whose keys
    agree must agree coefficient for coefficient and radius for radius (rtol, atol); every slot,
    flipped or not, must agree in its centre (rtol, atol) and in its bound |centre| + sum |coef| +
    radius per component (moving a term to the radius leaves the bound unchanged up to rounding;
    downstream products over-approximate differently, hence rtol_bound_flipped). Bugs show up as
    centres or bounds that differ at O(1).
    """
    cnt0, cnt1 = H0.cnt[:, slots], H1.cnt[:, slots]
    k0, k1 = H0.key[:, slots], H1.key[:, slots]
    nm = k0.shape[-1]
    live0 = np.arange(nm) < cnt0[..., None]
    live1 = np.arange(nm) < cnt1[..., None]
    same = (cnt0 == cnt1) & np.all(np.where(live0, k0, -1) == np.where(live1, k1, -1), axis=-1)
    c0, c1 = H0.coef[:, slots], H1.coef[:, slots]
    r0, r1 = H0.rad[:, slots], H1.rad[:, slots]
    np.testing.assert_allclose(
        np.where(live0[..., None] & same[..., None, None], c1, 0.0),
        np.where(live0[..., None] & same[..., None, None], c0, 0.0),
        rtol=rtol,
        atol=atol,
    )
    np.testing.assert_allclose(np.where(same[..., None], r1, 0.0), np.where(same[..., None], r0, 0.0), rtol=rtol, atol=atol)
    np.testing.assert_allclose(c1[..., 0, :], c0[..., 0, :], rtol=rtol, atol=atol)
    b0 = np.where(live0[..., None], np.abs(c0), 0.0).sum(-2) + r0
    b1 = np.where(live1[..., None], np.abs(c1), 0.0).sum(-2) + r1
    _assert_close_masked(b1, b0, same, rtol, rtol_bound_flipped, atol)
    return float(same.mean())


def _assert_close_masked(b1, b0, same, rtol, rtol_flipped, atol):
    r = np.where(same[..., None], rtol, rtol_flipped)
    bad = np.abs(b1 - b0) > atol + r * np.abs(b0)
    assert not bad.any(), f"{int(bad.sum())} bound components differ, e.g. at {np.argwhere(bad)[:3].tolist()}"


def assert_slices_match_host_and_fd(m, d, rng, n_points: int = 4):
    """Every constraint row of ``d``: the device slicer's values equal the host evaluation of the
    read-back arena (``eval_batch``: value + radius, 1e-12) and its Jacobian equals central finite
    differences of its own values, at ``n_points`` random k in [-0.9, 0.9]^7."""
    from waitr_warp.kernels import layout as L
    from waitr_warp.reachability import reach as R
    from waitr_warp.reachability.arena import eval_batch, read_arena

    rows = np.arange(d.n_t * L.NCON, dtype=np.int32)
    sl = R.ConstraintSlicer(m, d, rows)
    H = read_arena(d.arena)
    t_idx, c_idx = rows // L.NCON, rows % L.NCON
    for _ in range(n_points):
        k = rng.uniform(-0.9, 0.9, 7)
        v0, J = sl(k)
        ref = np.empty(len(rows))
        for c in np.unique(c_idx):
            s = c_idx == c
            val, rad = eval_batch(H, t_idx[s], L.CON + int(c), np.tile(k, (int(s.sum()), 1)))
            ref[s] = val[:, 0] + rad[:, 0]
        np.testing.assert_allclose(v0, ref, rtol=1e-12, atol=1e-12)
        h = 1e-6
        Jfd = np.stack([(sl(k + h * e)[0] - sl(k - h * e)[0]) / (2 * h) for e in np.eye(7)], axis=1)
        np.testing.assert_allclose(J, Jfd, rtol=1e-5, atol=1e-6 * (1 + np.abs(v0).max()))


def sample_error_points(m, rng, n: int, n_t: int):
    """Sample points for the tracking-error containment tests: interval index i (n,), time t (n,) [s]
    (10 % at interval ends), k (n, 7) (a quarter at box corners, a twelfth at 0) and the 14 error
    factors x (n, 14) in [-1, 1] (70 % of the rows at box corners)."""
    i = rng.integers(0, n_t, size=n)
    u = rng.uniform(0, 1, size=n)
    u[: n // 10] = rng.choice([0.0, 1.0], size=n // 10)
    t = (i + u) * m.t_f / n_t
    k = rng.uniform(-1, 1, size=(n, 7))
    k[: n // 4] = np.sign(k[: n // 4])
    k[n // 4 : n // 3] = 0.0
    x = rng.uniform(-1, 1, (n, 14))
    corner = rng.uniform(size=n) < 0.7
    x[corner] = np.sign(x[corner])
    return i, t, k, x
