"""Bad input gives clear errors naming the argument, index and bound; nothing aborts the
interpreter (the crash-prone cases run in a subprocess)."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

import puj


@pytest.fixture
def arm():
    return puj.Arm(segments=4)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_q_is_named(arm, bad):
    q = arm.rest_configuration()
    q[6] = bad
    for f in (arm.forward, arm.tip, arm.jacobian, arm.jacobian_pinv):
        with pytest.raises(ValueError, match=r"q\[6\] is not finite"):
            f(q)


def test_non_finite_in_batch_names_item(arm):
    q = np.tile(arm.rest_configuration(), (5, 1))
    q[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"batch item 3: q\[2\] is not finite"):
        arm.forward(q)


@pytest.mark.parametrize(
    ("shape", "pattern"),
    [
        ((15,), r"q: expected shape \(16,\) or \(B, 16\), got \(15,\)"),
        ((2, 3, 16), r"got \(2, 3, 16\)"),
        ((), r"got \(\)"),
    ],
)
def test_wrong_q_shape(arm, shape, pattern):
    with pytest.raises(ValueError, match=pattern):
        arm.forward(np.zeros(shape))


def test_wrong_frames_shape_and_content(arm):
    frames = arm.forward(arm.rest_configuration())
    with pytest.raises(ValueError, match=r"frames: expected shape \(5, 4, 4\)"):
        arm.estimate(frames[:4])
    bad = frames.copy()
    bad[2, 0, 1] = 0.2
    with pytest.raises(ValueError, match=r"frames\[2\]: rotation is not orthonormal .* tolerance"):
        arm.estimate(bad)
    bad = frames.copy()
    bad[3, 3, 0] = 1.0
    with pytest.raises(ValueError, match=r"frames\[3\]: last row must be \[0, 0, 0, 1\]"):
        arm.estimate(bad)
    bad = frames.copy()
    bad[1, 2, 3] = np.inf
    with pytest.raises(ValueError, match=r"frames\[1\]\[2, 3\] is not finite"):
        arm.estimate(bad)
    bad = frames.copy()
    bad[4, :3, :3] *= -1  # a reflection, det = −1
    with pytest.raises(ValueError, match=r"frames\[4\]: rotation is not orthonormal"):
        arm.estimate(bad)


def test_unknown_names(arm):
    with pytest.raises(ValueError, match=r"method: unknown value \"eul\"; expected one of"):
        arm.estimate(arm.forward(arm.rest_configuration()), "eul")
    with pytest.raises(ValueError, match=r"parametrization: unknown value \"pcc\""):
        puj.Arm(parametrization="pcc")
    with pytest.raises(ValueError, match=r"method: unknown value"):
        arm.jacobian(arm.rest_configuration(), "numeric")
    tf = puj.Arm(parametrization="torsion_free")
    with pytest.raises(ValueError, match=r"defined for parametrization \"paper\""):
        tf.estimate(tf.forward(tf.rest_configuration()), "paper")


def test_wrong_types(arm):
    with pytest.raises(ValueError, match=r"q: expected an array of real numbers"):
        arm.forward(["a"] * 16)
    with pytest.raises(TypeError, match=r"config: expected puj.Config"):
        puj.Arm(config=3)
    # Integer and list input is accepted and converted.
    np.testing.assert_array_equal(arm.forward([0] * 16)[4], np.eye(4))


def test_config_errors_name_the_key(tmp_path):
    with pytest.raises(ValueError, match=r"unknown field `segmnets`"):
        puj.Config.from_toml("[arm]\nsegments = 4\nsegmnets = 3\n")
    with pytest.raises(ValueError, match=r"unknown field `estimaton`"):
        puj.Config.from_toml("[arm]\nsegments = 4\n[estimaton]\n")
    with pytest.raises(ValueError, match=r"segments"):
        puj.Config.from_toml('[arm]\nsegments = "four"\n')
    with pytest.raises(ValueError, match=r"arm.segment_length_m\[1\] = -0.1 must be"):
        puj.Config.from_toml("[arm]\nsegments = 2\nsegment_length_m = [0.1, -0.1]\n")
    with pytest.raises(ValueError, match=r"estimation.epsilon_rad = 3 must lie in \[0, 1\]"):
        puj.Config.from_toml("[arm]\nsegments = 2\n[estimation]\nepsilon_rad = 3.0\n")
    with pytest.raises(ValueError, match=r"missing field `segments`"):
        puj.Config.from_toml("[arm]\n")
    with pytest.raises(OSError, match=r"nope.toml"):
        puj.Config.load(tmp_path / "nope.toml")
    p = tmp_path / "bad.toml"
    p.write_text("[arm]\nsegments = 4\nwhat = 1\n")
    with pytest.raises(ValueError, match=r"(?s)bad.toml.*unknown field `what`"):
        puj.Arm(str(p))


def test_pinv_errors():
    with pytest.raises(ValueError, match=r"J\[1, 0\] is not finite"):
        puj.pinv(np.array([[1.0, 0.0], [np.nan, 1.0]]))
    with pytest.raises(ValueError, match=r"J: expected shape \(m, n\)"):
        puj.pinv(np.zeros(3))
    with pytest.raises(ValueError, match=r"damping = -1 is outside"):
        puj.pinv(np.eye(2), damping=-1.0)


CRASH_PRONE = textwrap.dedent(
    """
    import numpy as np, puj
    arm = puj.Arm(segments=4)
    sim = puj.sim.SoftArmSim(puj.Config.paper_arm())
    ctl = puj.TaskSpaceController(puj.Config.paper_arm())
    cases = [
        lambda: arm.forward(np.zeros((0, 16))),                    # empty batch
        lambda: arm.forward(np.zeros(32)[::2]),                    # non-contiguous
        lambda: arm.forward(np.zeros(16, dtype=np.float32)),       # other dtype
        lambda: arm.forward(np.full(16, 1e308)),                   # huge values
        lambda: arm.estimate(np.zeros((5, 4, 4))),                 # all-zero frames
        lambda: arm.estimate(np.full((5, 4, 4), 1e308)),
        lambda: arm.jacobian_pinv(np.full(16, 1e154)),
        lambda: arm.forward(np.zeros((2, 16), order="F")),
        lambda: arm.forward(object()),
        lambda: arm.forward(None),
        lambda: arm.estimate(np.zeros((3, 5, 4, 4))),
        lambda: puj.pinv(np.zeros((6, 16))),
        lambda: puj.pinv(np.zeros((0, 3))),
        lambda: puj.pinv(np.full((6, 16), 1e300)),
        lambda: puj.pcc.transform(np.nan, 0.1, 0.1),
        lambda: puj.pcc.from_transform(np.eye(3)),
        lambda: puj.Arm(segments=0),
        lambda: puj.Arm(segments=10**9),
        lambda: puj.Config.from_toml("\\x00["),
        lambda: sim.step(float("nan")),
        lambda: sim.step(1e12),
        lambda: sim.step(-1.0),
        lambda: sim.set_pressures(np.full((4, 4), 1e300)),
        lambda: sim.set_pressures(np.zeros((4, 3))),
        lambda: sim.solve_static(np.full((4, 4), np.nan)),
        lambda: sim.solve_static(None, tip_mass=1e300),
        lambda: sim.solve_static(None, tip_force=[1e308, 0, 0]),
        lambda: sim.set_loads(tip_spring=([0, 0, 0.6], -5.0)),
        lambda: sim.reset(object()),
        lambda: ctl.update(np.full((5, 4, 4), np.nan), [0, 0, 0.5], 0.05),
        lambda: ctl.update(arm.forward(arm.rest_configuration()), [0, 0, 1e308], 0.05),
        lambda: ctl.update(arm.forward(arm.rest_configuration()), [0, 0, 0.5], 0.0),
        lambda: ctl.update(arm.forward(arm.rest_configuration()), np.eye(3), 0.05),
        lambda: ctl.reset(np.full((4, 4), -1.0)),
        lambda: ctl.torques_of(np.zeros((2, 2))),
    ]
    for i, case in enumerate(cases):
        try:
            out = case()
            if isinstance(out, np.ndarray) and out.size and not np.isfinite(out).all():
                # Finite input with overflow may give inf, but never a crash.
                pass
        except (ValueError, TypeError, OverflowError, puj.ConvergenceError):
            pass
    print("survived", len(cases))
    """
)


def test_crash_prone_inputs_do_not_abort_the_interpreter():
    r = subprocess.run(
        [sys.executable, "-c", CRASH_PRONE], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 0, r.stderr
    assert "survived" in r.stdout
    assert "panicked" not in r.stderr


def test_device_and_file_errors_are_os_errors_and_bad_input_value_errors():
    # The taxonomy the CLI relies on: it catches (ValueError, OSError) at its one entry point.
    assert issubclass(puj.DeviceError, OSError)
    assert not issubclass(puj.DeviceError, RuntimeError)
    assert issubclass(puj.ConvergenceError, RuntimeError)
    for name in ("NatNetSource", "SimulatedRig", "Valves"):
        assert issubclass(getattr(puj._core, name), puj._core.NativeDevice), name
