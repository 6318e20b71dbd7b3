"""The simulated motion-capture model: the Kabsch fit recovers known poses, and offsets and noise
act as specified."""

import numpy as np
import pytest

from puj.sim.mocap import SimulatedMocap, fit_rigid

from conftest import random_pose


def test_fit_rigid_recovers_a_known_pose(rng):
    template = rng.normal(size=(5, 3))
    for _ in range(50):
        t = random_pose(rng)
        observed = template @ t[:3, :3].T + t[:3, 3]
        np.testing.assert_allclose(fit_rigid(template, observed), t, atol=1e-12)


def test_noise_free_mocap_without_offset_is_exact(rng):
    frames = np.stack([random_pose(rng) for _ in range(5)])
    np.testing.assert_allclose(SimulatedMocap().measure(frames), frames, atol=1e-12)


def test_pivot_offset_shifts_position_in_the_end_cap_plane(rng):
    frames = np.stack([random_pose(rng) for _ in range(5)])
    m = SimulatedMocap(pivot_offset_m=0.01, seed=3).measure(frames)
    local = np.einsum("bji,bj->bi", frames[:, :3, :3], m[:, :3, 3] - frames[:, :3, 3])
    np.testing.assert_allclose(np.linalg.norm(local, axis=1), 0.01, atol=1e-12)
    np.testing.assert_allclose(local[:, 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(m[:, :3, :3], frames[:, :3, :3], atol=1e-12)


def test_marker_noise_has_the_stated_size():
    frames = np.tile(np.eye(4), (4000, 1, 1))
    m = SimulatedMocap(noise_m=0.5e-3, seed=1).measure(frames)
    # The fitted pivot averages four markers: per-axis std ≈ σ/2.
    std = m[:, :3, 3].std(axis=0)
    np.testing.assert_allclose(std, 0.25e-3, rtol=0.1)


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match="noise_m = -1"):
        SimulatedMocap(noise_m=-1)
    with pytest.raises(ValueError, match=r"frames: expected shape \(n\+1, 4, 4\)"):
        SimulatedMocap().measure(np.zeros((3, 3)))
