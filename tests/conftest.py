"""Shared fixtures: Warp devices (CPU always, CUDA where present), the default extended arm."""

import os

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


@pytest.fixture(scope="session")
def arm():
    from waitr_warp.robot import ExtendedArm, load_robot

    return ExtendedArm(load_robot())


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
