"""``puj mocap register``: the registration and body offsets from the straight rest pose.

Synthetic raw poses are built from a known registration R and known offsets O_i as
``T_i = R⁻¹ · S_i_rest · O_i`` (the inverse of ``S_i = R · T_i · O_i⁻¹``), optionally with noise
drawn here, and the recovered transforms are compared with the known ones. Rotation averaging
is checked against SciPy's ``Rotation.mean`` (an independent implementation of the quaternion
average). The command itself runs on libmotioncapture's mock kind streaming such poses.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import puj
from puj import cli
from puj.drivers.frames import from_transform_config
from puj.drivers.motioncapture import MotionCaptureSource
from puj.registration import average_rotation, register, rest_frames

from conftest import homogeneous, random_pose, require, rot_x, rot_z

Rotation = require("scipy.spatial.transform").Rotation

FIXED = settings(derandomize=True, max_examples=20, deadline=None)
NAMES = ["base", "s1", "s2", "s3", "tip"]
REST = rest_frames(puj.Config.paper_arm())


def small_pose(rng: np.random.Generator, t_m: float, a_rad: float) -> np.ndarray:
    """A pose with translation within ±t_m per axis and rotation angle up to a_rad."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0, a_rad)
    r = Rotation.from_rotvec(axis * angle).as_matrix()
    return homogeneous(r, rng.uniform(-t_m, t_m, size=3))


def raw_poses(reg: np.ndarray, offsets: np.ndarray, rest: np.ndarray = REST) -> np.ndarray:
    """(k, 4, 4) body poses in the mocap world that map exactly onto ``rest``."""
    return np.array([np.linalg.inv(reg) @ rest[i] @ offsets[i] for i in range(len(rest))])


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(Rotation.from_matrix(a[:3, :3].T @ b[:3, :3]).as_rotvec()))


def test_exact_poses_give_the_known_transforms(rng: np.random.Generator) -> None:
    reg = random_pose(rng)
    offsets = np.array([small_pose(rng, 0.02, 0.5) for _ in NAMES])
    samples = np.repeat(raw_poses(reg, offsets)[None], 3, axis=0)
    r = register(samples, REST, base_offset=offsets[0])
    np.testing.assert_allclose(r.registration, reg, atol=1e-12)
    np.testing.assert_allclose(r.offsets, offsets, atol=1e-12)
    assert r.samples == 3
    np.testing.assert_allclose(r.spread_m, 0.0, atol=1e-12)
    np.testing.assert_allclose(r.spread_rad, 0.0, atol=1e-7)
    np.testing.assert_allclose(r.residual_m, 0.0, atol=1e-12)
    # Without a base offset the base body's pivot is taken as the base frame itself.
    r0 = register(samples, REST)
    np.testing.assert_allclose(r0.offsets[0], np.eye(4), atol=1e-12)
    for i in range(len(NAMES)):
        np.testing.assert_allclose(
            r0.registration @ samples[0, i] @ np.linalg.inv(r0.offsets[i]), REST[i], atol=1e-12
        )


@FIXED
@given(st.integers(0, 2**32 - 1))
def test_noisy_poses_recover_the_transforms_within_the_noise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    reg = random_pose(rng)
    offsets = np.array([small_pose(rng, 0.03, 0.6) for _ in NAMES])
    exact = raw_poses(reg, offsets)
    n, sigma_p, sigma_r = 200, 0.2e-3, np.radians(0.2)
    k = len(NAMES)
    noise = np.tile(np.eye(4), (n, k, 1, 1))
    noise[:, :, :3, :3] = (
        Rotation.from_rotvec(rng.normal(0, sigma_r, (n * k, 3))).as_matrix().reshape(n, k, 3, 3)
    )
    noise[:, :, :3, 3] = rng.normal(0, sigma_p, (n, k, 3))
    samples = exact[None] @ noise  # each body perturbed in its own frame
    r = register(samples, REST, base_offset=offsets[0])
    # The averages err by ~σ/√n per axis; 6σ bounds, with the base rotation's error carried
    # over the base body's distance from the mocap origin.
    rot_tol = 6 * np.sqrt(3) * sigma_r / np.sqrt(n)
    pos_tol = 6 * np.sqrt(3) * sigma_p / np.sqrt(n)
    lever = np.linalg.norm(exact[0][:3, 3]) + 0.1
    assert angle_between(r.registration, reg) < rot_tol
    assert np.linalg.norm(r.registration[:3, 3] - reg[:3, 3]) < pos_tol + rot_tol * lever
    for i in range(1, len(NAMES)):
        # an offset's error combines the base body's and its own
        assert angle_between(r.offsets[i], offsets[i]) < 2 * rot_tol
        assert np.linalg.norm(r.offsets[i][:3, 3] - offsets[i][:3, 3]) < 2 * pos_tol + (
            2 * rot_tol * (np.linalg.norm(REST[i][:3, 3]) + 0.1)
        )
    # The reported spread is the noise's RMS magnitude, √3 σ (χ with 3n degrees of freedom).
    np.testing.assert_allclose(r.spread_m, np.sqrt(3) * sigma_p, rtol=0.15)
    np.testing.assert_allclose(r.spread_rad, np.sqrt(3) * sigma_r, rtol=0.15)
    assert np.all(r.residual_m > 0) and np.all(r.residual_m < 10 * sigma_p + 2 * rot_tol)


def test_rotation_average_is_scipys_quaternion_mean(rng: np.random.Generator) -> None:
    for _ in range(20):
        centre = Rotation.random(random_state=int(rng.integers(1 << 31)))
        spread = Rotation.from_rotvec(rng.normal(0, 0.2, (50, 3)))
        cluster = centre * spread
        np.testing.assert_allclose(
            average_rotation(cluster.as_matrix()), cluster.mean().as_matrix(), atol=1e-9
        )


def test_rotation_average_handles_quaternion_signs_and_exact_spreads() -> None:
    # ±170° about z: their quaternions point apart; the average is the 180° rotation.
    a = np.radians(170)
    np.testing.assert_allclose(average_rotation([rot_z(a), rot_z(-a)]), rot_z(np.pi), atol=1e-12)
    # A symmetric spread of ±θ about x and ±d along x: RMS spread θ and d exactly.
    theta, d = 0.01, 2e-3
    base = homogeneous(rot_z(0.3), [0.1, 0.2, 0.3])
    s = np.array(
        [
            [base @ homogeneous(rot_x(theta), [d, 0, 0])] + [REST[i] for i in range(1, 5)]
            for _ in range(1)
        ]
        + [[base @ homogeneous(rot_x(-theta), [-d, 0, 0])] + [REST[i] for i in range(1, 5)]]
    )
    r = register(s, REST)
    np.testing.assert_allclose(r.mean_poses[0], base, atol=1e-12)
    assert r.spread_m[0] == pytest.approx(d, rel=1e-9)
    assert r.spread_rad[0] == pytest.approx(theta, rel=1e-6)


def test_bad_input_names_the_argument() -> None:
    with pytest.raises(ValueError, match="samples: expected shape"):
        register(np.zeros((5, 4, 4)), REST)
    with pytest.raises(ValueError, match="rest: expected shape"):
        register(np.tile(np.eye(4), (2, 5, 1, 1)), REST[:3])
    bad = np.tile(np.eye(4), (2, 5, 1, 1))
    bad[1, 3, 0, 3] = np.nan
    with pytest.raises(ValueError, match=r"samples\[1, 3\] is not finite"):
        register(bad, REST)


def test_fragment_merges_into_a_config(rng: np.random.Generator) -> None:
    reg = random_pose(rng)
    offsets = np.array([small_pose(rng, 0.02, 0.5) for _ in NAMES])
    r = register(raw_poses(reg, offsets)[None], REST, base_offset=offsets[0])
    cfg = puj.Config.paper_arm().merged('[mocap]\nbackend = "natnet"\nbodies = [1, 2, 3, 4, 5]\n')
    merged = cfg.merged(r.to_toml("a header\nof two lines"))
    section = merged.section("mocap")
    np.testing.assert_allclose(from_transform_config(section["registration"]), reg, atol=1e-12)
    for i, o in enumerate(section["offsets"]):
        np.testing.assert_allclose(from_transform_config(o), offsets[i], atol=1e-12)


def mock_config(poses: np.ndarray, base_offset: np.ndarray, names: list[str]) -> str:
    """A config TOML for libmotioncapture's mock streaming ``poses`` under ``names``."""
    bodies = []
    for name, t in zip(names, poses, strict=True):
        x, y, z, w = (float(v) for v in Rotation.from_matrix(t[:3, :3]).as_quat())
        p = [float(v) for v in t[:3, 3]]
        bodies.append(f"{name}({p[0]!r},{p[1]!r},{p[2]!r},{w!r},{x!r},{y!r},{z!r})")
    qx, qy, qz, qw = Rotation.from_matrix(base_offset[:3, :3]).as_quat()
    offset0 = (
        f"{{ translation_m = {[float(v) for v in base_offset[:3, 3]]}, "
        f"rotation_xyzw = {[float(qx), float(qy), float(qz), float(qw)]} }}"
    )
    fragment = (
        '[mocap]\nbackend = "motioncapture"\nkind = "mock"\n'
        + f"bodies = {NAMES!r}\n".replace("'", '"')
        + f"offsets = [{offset0}, {{}}, {{}}, {{}}, {{}}]\n"
        + f'options = {{ rigid_bodies = "{";".join(bodies)}", frequency = "100" }}\n'
    )
    return puj.Config.paper_arm().merged(fragment).to_toml()


def test_cli_registers_a_mock_system(tmp_path, rng: np.random.Generator, capsys) -> None:
    reg = random_pose(rng)
    offsets = np.array([small_pose(rng, 0.02, 0.5) for _ in NAMES])
    path = tmp_path / "arm.toml"
    path.write_text(mock_config(raw_poses(reg, offsets), offsets[0], NAMES))
    out = tmp_path / "reg.toml"
    rc = cli.main(
        ["mocap", "register", "--config", str(path), "--samples", "20", "--out", str(out)]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "residual mm" in printed and f"wrote {out}" in printed
    text = out.read_text()
    assert text.startswith("# puj mocap register: 20 samples from motioncapture")
    merged = puj.Config.load(path).merged(text)
    section = merged.section("mocap")
    # float32 poses in libmotioncapture
    np.testing.assert_allclose(from_transform_config(section["registration"]), reg, atol=2e-6)
    for i, o in enumerate(section["offsets"]):
        np.testing.assert_allclose(from_transform_config(o), offsets[i], atol=2e-6)
    # With the fragment, the source reports the model's rest frames.
    with MotionCaptureSource(merged) as source:
        assert source.wait(10.0)
        m = source.read()
        assert m.valid.all()
        np.testing.assert_allclose(m.frames, REST, atol=2e-6)


def test_cli_names_the_body_that_never_shows(tmp_path, rng: np.random.Generator, capsys) -> None:
    poses = raw_poses(random_pose(rng), np.tile(np.eye(4), (5, 1, 1)))
    streamed = ["base", "s1", "xx", "s3", "tip"]  # s2 is not streamed
    path = tmp_path / "arm.toml"
    path.write_text(mock_config(poses, np.eye(4), streamed))
    rc = cli.main(
        ["mocap", "register", "--config", str(path), "--samples", "5", "--timeout", "0.3"]
    )
    assert rc == 1  # a device that did not deliver: TimeoutError
    err = capsys.readouterr().err
    assert "0 of 5 samples" in err and "mocap.bodies[2] = 's2' invalid in 100 %" in err


def test_cli_check_on_a_mock_system(tmp_path, rng: np.random.Generator, capsys) -> None:
    poses = raw_poses(random_pose(rng), np.tile(np.eye(4), (5, 1, 1)))
    path = tmp_path / "arm.toml"
    path.write_text(mock_config(poses, np.eye(4), NAMES))
    rc = cli.main(["mocap", "check", "--config", str(path), "--duration", "1", "--every", "0.5"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    for name in NAMES:
        assert f"  {name}: valid 100.0 %" in printed, printed
    assert printed.rstrip().endswith("OK"), printed
