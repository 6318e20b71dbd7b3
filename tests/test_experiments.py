"""The experiments and the command line, run as a user runs them (``--quick``), checked against
physics rather than against their own output."""

import json

import numpy as np
import pytest

import puj

from conftest import CONFIGS
from conftest import puj_cli as puj_any
from conftest import puj_ok as puj_cli

MODELS = ("puj_paper", "puj_paper_regularized", "puj_torsion_free", "puj_twist", "pcc")
CASES = ("planar", "gravity_load", "helical", "helical_step", "ramp_x0", "ramp_x0_mocap")


@pytest.fixture(scope="module")
def model_accuracy(tmp_path_factory):
    out = tmp_path_factory.mktemp("model-accuracy")
    r = puj_cli("experiment", "model-accuracy", "--out", str(out), "--quick")
    return out, json.loads((out / "summary.json").read_text()), r


def test_model_accuracy_writes_every_output(model_accuracy):
    out, summary, r = model_accuracy
    assert set(summary["cases"]) == set(CASES)
    for case in CASES:
        assert set(summary["cases"][case]) == set(MODELS)
        for m in MODELS:
            assert set(summary["cases"][case][m]) == {
                "max_position_error_m",
                "rmse_position_m",
                "max_orientation_error_rad",
            }
        assert (out / f"{case}.csv").is_file()
    for f in ("fig6_position_error.png", "fig7_ramp_error.png", "report.md"):
        assert (out / f).stat().st_size > 1000
    assert "| planar | pcc |" in r.stdout
    assert summary["wall_time_s"] < 60


def test_puj_is_exact_on_planar_bends_and_pcc_is_not(model_accuracy):
    _, summary, _ = model_accuracy
    for case in ("planar", "gravity_load", "ramp_x0"):
        for m in ("puj_paper_regularized", "puj_torsion_free", "puj_twist"):
            e = summary["cases"][case][m]
            assert e["max_position_error_m"] < 1e-9, (case, m, e)
            assert e["max_orientation_error_rad"] < 1e-9, (case, m, e)
        # Non-constant curvature (dynamics, gravity, load) is what PCC cannot describe.
        assert summary["cases"][case]["pcc"]["max_position_error_m"] > 1e-3


def test_motion_capture_and_helical_cases_carry_error_for_every_model(model_accuracy):
    _, summary, _ = model_accuracy
    for case in ("helical_step", "ramp_x0_mocap"):
        for m in MODELS:
            assert summary["cases"][case][m]["max_position_error_m"] > 1e-4
    for m in ("puj_paper", "puj_torsion_free", "pcc"):
        assert summary["cases"]["helical"][m]["max_position_error_m"] > 1e-4


def test_twist_aware_puj_beats_pcc_fivefold_on_the_helical_case(model_accuracy):
    _, summary, _ = model_accuracy
    hel = summary["cases"]["helical"]
    assert hel["puj_twist"]["max_position_error_m"] <= hel["pcc"]["max_position_error_m"] / 5
    # The case twists the segments (what the four-variable models cannot represent).
    assert summary["assumptions"]["helical"]["max_twist_rad"] > 1e-3


def test_sweeps_are_reported(model_accuracy):
    out, summary, _ = model_accuracy
    assert [r["gj_over_ei"] for r in summary["torsion_sweep"]] == [0.5625, 10.0]
    for r in summary["noise_sweep"]:
        assert r["regularized_rmse_m"] <= r["gated_rmse_m"], r
    assert all("ratio_position" in r for r in summary["ratio_sweep"])
    report = (out / "report.md").read_text()
    for heading in ("under marker noise", "torsional stiffness", "Fig. 7 ratio"):
        assert heading in report


@pytest.fixture(scope="module")
def reach(tmp_path_factory):
    out = tmp_path_factory.mktemp("reach")
    puj_cli("experiment", "reach", "--out", str(out), "--quick")
    return out, json.loads((out / "summary.json").read_text())


def test_reach_under_unknown_loads(reach):
    out, summary = reach
    assert set(summary["loads"]) == {"0g", "100g", "200g", "500g"}
    for load, per in summary["loads"].items():
        for model in ("puj", "baseline"):
            m = per[model]
            assert m["mean_steady_error_m"] < 4e-3, (load, model, m)
            assert 0 < m["settling_time_s"] < 8, (load, model, m)
    assert (out / "fig8_reach.png").stat().st_size > 1000


def test_along_and_cross_split_a_lag_from_a_path_offset():
    """A tip 3 mm behind a reference moving along x and 2 mm beside it: 3 mm along (mean −3,
    behind), 2 mm across; where the reference stands still, all of the error is across."""
    from puj.experiments._common import along_and_cross

    n = 50
    velocity = np.tile([0.02, 0.0, 0.0], (n, 1))
    error = np.tile([-3e-3, 2e-3, 0.0], (n, 1))
    s = along_and_cross(error, velocity)
    assert s["along_rmse_m"] == pytest.approx(3e-3)
    assert s["along_mean_m"] == pytest.approx(-3e-3)
    assert s["cross_rmse_m"] == pytest.approx(2e-3)
    # A stop at the last 10 samples (a vertex): their 3.6 mm error is all across.
    velocity[-10:] = 0.0
    s = along_and_cross(error, velocity)
    assert s["along_rmse_m"] == pytest.approx(3e-3 * np.sqrt(40 / 50))
    assert s["along_mean_m"] == pytest.approx(-3e-3)
    rmse = np.sqrt(np.mean(np.sum(error**2, axis=1)))
    assert s["along_rmse_m"] ** 2 + s["cross_rmse_m"] ** 2 == pytest.approx(rmse**2)
    # Any direction of travel: the split does not depend on the frame.
    rng = np.random.default_rng(3)
    v, e = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)) * 1e-3
    a = along_and_cross(e, v)
    assert a["along_rmse_m"] ** 2 + a["cross_rmse_m"] ** 2 == pytest.approx(np.mean(e**2) * 3)
    r = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    b = along_and_cross(e @ r.T, v @ r.T)
    assert b == pytest.approx(a)


def test_track_and_drawer(tmp_path):
    puj_cli("experiment", "track", "--out", str(tmp_path / "t"), "--quick")
    t = json.loads((tmp_path / "t" / "summary.json").read_text())
    assert set(t["loads"]) == {"0g", "100g", "200g", "500g"}
    extent = max(t["reference_extent_m"][:2])
    for per in t["loads"].values():
        # Tracking lags the moving reference, but stays within a fraction of the star's size.
        assert per["puj"]["rmse_m"] < 0.15 * extent
        for m in per.values():
            parts = m["along_rmse_m"] ** 2 + m["cross_rmse_m"] ** 2
            assert parts == pytest.approx(m["rmse_m"] ** 2, rel=1e-9)
    puj_cli("experiment", "drawer", "--out", str(tmp_path / "d"), "--quick")
    d = json.loads((tmp_path / "d" / "summary.json").read_text())
    pull = np.linalg.norm(np.subtract(d["target2_m"], d["handle_m"]))
    for m in d["controllers"].values():
        assert m["steady_error_target2_m"] < 0.02
        # Holding the drawer open takes the spring force at the reached opening.
        reached = pull - m["steady_error_target2_m"]
        assert abs(m["final_force_n"] - d["spring_n_per_m"] * reached) < 0.02 * d["spring_n_per_m"]


def test_demo_is_the_main_job(tmp_path):
    r = puj_cli("demo", "--out", str(tmp_path / "demo"))
    assert "RMSE" in r.stdout and "puj" in r.stdout
    s = json.loads((tmp_path / "demo" / "summary.json").read_text())
    assert set(s["loads"]) == {"200g"}
    for f in ("fig9_track.png", "arm_under_load.png"):
        assert (tmp_path / "demo" / f).stat().st_size > 1000


def test_calibration_recovers_the_rod_stiffness(tmp_path):
    from puj.experiments import calibrate

    out = tmp_path / "k.toml"
    result = calibrate.run(out, quick=True)
    k = result["stiffness"]
    cfg = puj.Config.paper_arm()
    e, w, length = 1e6, 0.10, 0.15
    # Axial: EA/L of a 10 cm square, 1 MPa, 0.15 m segment.
    np.testing.assert_allclose(k[:, 2], e * w * w / length, rtol=0.02)
    # Bending: EI/L at the tip segment, stiffened by the weight hanging below upper segments.
    ei_l = e * w**4 / 12 / length
    np.testing.assert_allclose(k[-1, :2], ei_l, rtol=0.05)
    assert np.all(np.diff(k[:, 0]) < 0) and np.all(k[:, :2] >= ei_l * 0.99)
    assert (result["r2"] > 0.99).all()
    merged = cfg.merged(out.read_text())
    assert "stiffness" in merged.to_toml()


def static_bending_stiffness(cfg: puj.Config, level: float = 0.3) -> np.ndarray:
    """The θ1-plane stiffness matrix of the hanging arm from the simulator's static solver: each
    segment's ``±level`` bending step alone (the others vented), every segment's θ1 response
    (the PUJ estimate of the solved frames) per unit torque, inverted and symmetrised."""
    from puj.sim import SoftArmSim

    n = cfg.segments
    arm, sim, ctl = puj.Arm(cfg), SoftArmSim(cfg), puj.TaskSpaceController(cfg)
    p_max = ctl.pressure_limits[1]

    def theta1(p):
        return arm.estimate(np.asarray(sim.solve_static(p).frames)).reshape(n, 4)[:, 1]

    rest = theta1(np.zeros((n, 4)))
    compliance = np.zeros((n, n))
    for i in range(n):
        for sign in (1, -1):
            p = np.zeros((n, 4))
            p[i] = np.clip(puj.chambers_from_components(sign * level * p_max, 0, 0), 0, None)
            compliance[:, i] += 0.5 * (theta1(p) - rest) / ctl.torques_of(p)[i, 0]
    k = np.linalg.inv(compliance)
    return 0.5 * (k + k.T)


def test_calibration_finds_the_weight_coupling_the_segments(tmp_path):
    """``puj calibrate`` fits, from its held steps on the simulated rig (dynamics, noise,
    latency, valves), the bending stiffness matrix that the static solver gives for the same
    steps: its diagonal within 1 %, the coupling between segments within 3 % of its largest
    entry. Without gravity there is none (below 0.5 % of a segment's own stiffness)."""
    from puj.experiments import calibrate

    cfg = puj.Config.paper_arm()
    result = calibrate.run(tmp_path / "k.toml", quick=True)
    k = static_bending_stiffness(cfg)
    np.testing.assert_allclose(result["stiffness"][:, 0], np.diag(k), rtol=0.01)
    off = k - np.diag(np.diag(k))
    assert off[0, 1] > 0.05 * k[0, 0]  # the weight of three segments below the bend
    np.testing.assert_allclose(result["coupling"], off, atol=0.03 * off.max())
    merged = cfg.merged((tmp_path / "k.toml").read_text())
    np.testing.assert_allclose(
        merged.section("controller")["bending_coupling"], result["coupling"], rtol=1e-5
    )
    weightless = tmp_path / "weightless.toml"
    weightless.write_text("[arm]\nsegments = 4\n[sim]\ngravity_m_s2 = [0.0, 0.0, 0.0]\n")
    free = calibrate.run(tmp_path / "k0.toml", quick=True, config=weightless)
    assert np.abs(free["coupling"]).max() < 0.005 * free["stiffness"][:, 0].min()


def test_a_tip_load_adds_its_weight_times_the_lever_to_the_coupling(tmp_path):
    """What ``controller.load_estimation_s`` assumes of a load (``control/load.rs``): the
    bending stiffness matrix the simulated rig shows with 0.5 kg at the tip, less the unloaded
    one, is ``m g`` times the lever from the later of two bends to the tip (``L_j/2 + Σ_{k>j}
    L_k``, ``L_i/3 + …`` on the diagonal): within 6 % over the whole matrix (both calibrated
    from the rig's held steps, noise and latency included)."""
    from puj.calibration import calibrate
    from puj.experiments.calibrate import excitation
    from puj.io import SimulatedRig

    cfg = puj.Config.paper_arm()

    def bending(mass):
        rig = SimulatedRig(cfg, tip_mass_kg=mass, noise_m=0.2e-3, latency_s=0.01, seed=3)
        r = calibrate(cfg, rig, rig, rig, excitation(True))
        return np.diag(r["stiffness"][:, 0]) + r["coupling"]

    m, n = 0.5, cfg.segments
    lengths = np.full(n, 0.15)
    beyond = np.concatenate([np.cumsum(lengths[::-1])[::-1][1:], [0.0]])
    later = np.maximum.outer(np.arange(n), np.arange(n))
    own = np.where(np.eye(n, dtype=bool), 1 / 3, 1 / 2)
    want = m * 9.80665 * (own * lengths[later] + beyond[later])
    got = bending(m) - bending(0.0)
    assert np.linalg.norm(got - want) < 0.06 * np.linalg.norm(want), (got, want)


def test_the_load_estimate_weighs_the_simulated_rigs_tip_load():
    """``TaskSpaceController.load_kg`` (``controller.load_estimation_s``) on the simulated rig
    (dynamics, marker noise, latency, valves): circling for 40 s, the estimate with 0.5 kg at
    the tip exceeds the unloaded one by 0.5 kg within 15 %, and the unloaded one is within
    0.1 kg of zero (what the calibration's stiffness leaves unexplained)."""
    from puj.io import SimulatedRig

    cfg = puj.Config.paper_arm().merged("[estimation]\nposition_noise_m = 0.0002\n")

    def estimate(mass):
        rig = SimulatedRig(cfg, tip_mass_kg=mass, noise_m=0.2e-3, latency_s=0.01, seed=3)
        ctl = puj.TaskSpaceController(cfg)
        dt = 1 / ctl.rate_hz
        centre = rig.read().frames[-1, :3, 3] - [0.0, 0.0, 0.004]
        w = 2 * np.pi / 8.0
        for k in range(1, int(40 / dt) + 1):
            t = k * dt
            rig.wait_until(t)
            c, s = np.cos(w * t), np.sin(w * t)
            target = centre + 0.06 * np.array([c, s, 0.0])
            v = 0.06 * w * np.array([-s, c, 0.0, 0.0, 0.0, 0.0])
            rig.write(ctl.update(rig.read().frames, target, dt, target_velocity=v))
        return ctl.load_kg

    none, loaded = estimate(0.0), estimate(0.5)
    assert abs(none) < 0.1, none
    assert loaded - none == pytest.approx(0.5, rel=0.15), (none, loaded)


def test_cli_errors_are_clear(tmp_path):
    missing = str(tmp_path / "missing.toml")
    r = puj_any("experiment", "model-accuracy", "--out", str(tmp_path), "--config", missing)
    assert r.returncode == 2 and "missing.toml" in r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    r = puj_any("experiment", "nope", "--out", "x")
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_held_out_paths_leave_no_drift_over_laps(tmp_path):
    """``puj experiment paths`` on two closed paths (a circle, and an S-shaped arm turning),
    three laps each at 0 and 200 g: the mean chamber pressure of lap 3 is within 10 % of lap
    1's for both laws (before the prediction and the effort relaxation it tripled on the
    circle), and the tracking error stays bounded. The report has a row per path, load and
    law. (The figure-eight, and the baseline's circle at 500 g, still settle into costlier
    shapes: README, "Held-out paths".)"""
    from puj.experiments import paths

    r = paths.run(tmp_path, only=["circle", "s_circle"], loads={"0g": 0.0, "200g": 0.2})
    report = (tmp_path / "report.md").read_text()
    for name in ("circle", "s_circle"):
        for load in ("0g", "200g"):
            assert f"| {name} | {load} |" in report
            for model in ("puj", "baseline"):
                m = r["paths"][name][load][model]
                laps = m["lap_mean_pressure_pa"]
                assert len(laps) == 3
                assert abs(laps[2] / laps[0] - 1) < 0.1, (name, load, model, laps)
                assert m["rmse_m"] < 0.02, (name, load, model, m)


ARM_OF_ITS_OWN = """
# Not the paper's arm: five shorter, stiffer segments.
[arm]
segments = 5
segment_length_m = 0.10
[material]
cross_section = "square"
width_m = 0.10
density_kg_m3 = 1000.0
youngs_modulus_pa = 1.5e6
poisson_ratio = 0.5
"""


def test_an_arm_of_its_own_is_calibrated_then_tracks(tmp_path):
    """The bring-up a lab does on an arm that is not the paper's: ``puj calibrate --sim`` finds
    its rod stiffness (EA/L, and EI/L at the tip segment, from its own material and length),
    and with that fragment laid over its config both laws track the star recorded from it."""
    arm = tmp_path / "arm.toml"
    arm.write_text(ARM_OF_ITS_OWN)
    frag = tmp_path / "k.toml"
    puj_cli("calibrate", "--sim", "--quick", "--config", str(arm), "--out", str(frag))
    k = puj.Config.load(arm).merged(frag.read_text()).section("controller")["stiffness"]
    k = np.array(k)
    e, w, length = 1.5e6, 0.10, 0.10
    assert k.shape == (5, 3)
    np.testing.assert_allclose(k[:, 2], e * w * w / length, rtol=0.02)
    np.testing.assert_allclose(k[-1, :2], e * w**4 / 12 / length, rtol=0.05)
    arm.write_text(ARM_OF_ITS_OWN + frag.read_text())
    puj_cli("experiment", "track", "--out", str(tmp_path / "t"), "--quick", "--config", str(arm))
    t = json.loads((tmp_path / "t" / "summary.json").read_text())
    extent = max(t["reference_extent_m"][:2])
    for per in t["loads"].values():
        for m in per.values():
            assert m["rmse_m"] < 0.15 * extent, m


def test_held_out_programs_fit_any_number_of_segments():
    """Every held-out program gives each segment of any arm its bend (it gave a 5-segment arm
    4 rows: `puj experiment paths` failed on it), and a segment's program does not depend on how
    many segments follow it."""
    from puj.experiments import paths

    for prog in paths.programs():
        for s in (0.0, 0.37, 1.9):
            c = {n: prog.components(s, n) for n in (1, 3, 4, 5, 7)}
            for n, cn in c.items():
                assert cn.shape == (n, 2), (prog.name, n)
                assert np.all(np.isfinite(cn))
            if prog.name.startswith("random"):
                np.testing.assert_array_equal(c[7][:4], c[4])
                np.testing.assert_array_equal(c[7][:5], c[5])


def test_first_mode_fit_recovers_a_damped_cosine():
    """:func:`puj.calibration.fit_damped_cosine` on a damped cosine of known frequency and
    damping, with a faster second mode and measurement noise on top: at 100 Hz, and at the
    loop's 20 Hz with ticks missing (the fresh measurements of a calibration step)."""
    from puj.calibration import fit_damped_cosine

    rng = np.random.default_rng(5)
    for dt, keep in ((0.01, 1.0), (0.05, 0.8)):
        t = np.arange(int(15 / dt)) * dt
        t = t[rng.random(t.size) < keep] if keep < 1 else t
        for f, zeta in ((0.8, 0.03), (1.55, 0.09), (2.5, 0.2)):
            wn = 2 * np.pi * f
            wd, sigma = wn * np.sqrt(1 - zeta**2), zeta * wn
            y = 0.05 * np.exp(-sigma * t) * np.cos(wd * t + 0.4) + 1e-3
            y += 0.004 * np.exp(-4 * sigma * t) * np.cos(min(5.3, 0.4 / (f * dt)) * wd * t)
            y += rng.normal(0, 2e-4, t.size)
            got_wn, got_zeta, amp = fit_damped_cosine(t, y)
            assert got_wn == pytest.approx(wn, rel=0.01), (dt, f)
            # At 20 Hz the most damped one rings for 30 samples: ζ and amplitude to 10 %.
            rel = 0.05 if dt < 0.05 else 0.1
            assert got_zeta == pytest.approx(zeta, rel=rel), (dt, f)
            assert amp == pytest.approx(0.05, rel=rel), (dt, f)


def test_calibrate_finds_the_first_mode_the_arm_rings_at(tmp_path):
    """``puj calibrate --sim`` fits the first mode from its own steps' ringing (at the loop's
    20 Hz, through the valves and the simulated motion capture) and writes it as
    ``controller.feedforward_notch_hz``: on the paper arm and a held-out arm it lies within 3 %
    of the mode ``examples/first_mode.py`` measures open loop with exact frames at 100 Hz and
    fast valves (1.55 and 1.60 Hz; README, "Held-out arms")."""
    import tomllib

    arms = ((CONFIGS / "paper_arm.toml", 1.55), (CONFIGS / "arms" / "taper4.toml", 1.60))
    for config, want in arms:
        frag = tmp_path / f"{config.stem}.toml"
        r = puj_cli("calibrate", "--sim", "--quick", "--config", str(config), "--out", str(frag))
        # The fragment's own value (both configs already carry one), and it loads.
        got = tomllib.loads(frag.read_text())["controller"]["feedforward_notch_hz"]
        assert got == pytest.approx(want, rel=0.03), config
        puj.Config.load(config).merged(frag.read_text())
        assert f"first mode: {got:.3f} Hz" in r.stdout
        assert "the loop's gain at it" in r.stdout
        # The paper arm's shipped kp is 0.44 of its 2ζω_n; taper4's 0.86 is warned of.
        assert ("warning" in r.stdout) == (config.stem == "taper4"), r.stdout


def test_calibrate_warns_of_a_kp_that_rings_the_first_mode(tmp_path):
    """On ``long3`` (ζ = 0.04, 2ζω_n = 0.63/s) the shipped kp of 0.8/s puts the loop's gain at
    the first mode above 1 (its reach rings, README "Held-out arms"): ``puj calibrate`` says so
    and names the kp of the paper arm's ratio."""
    config = CONFIGS / "arms" / "long3.toml"
    frag = tmp_path / "k.toml"
    r = puj_cli("calibrate", "--sim", "--quick", "--config", str(config), "--out", str(frag))
    gain = float(r.stdout.split("kp/(2ζω_n) = ")[1].split(" = ")[1].split()[0])
    assert 1.1 < gain < 1.4, r.stdout
    assert "warning: above 0.8 the loop rings at the first mode" in r.stdout


def test_the_feedforward_notch_keeps_a_recorded_path_from_ringing_the_arm():
    """A path recorded from the arm driven open loop carries the arm's own ringing at its first
    mode; commanded as a quasi-static velocity, that part drives the mode at resonance. On a
    held-out arm (``taper4``, ζ = 0.045), the circle at 0 g tracked with the notch at its
    measured first mode (``controller.feedforward_notch_hz``, as shipped) has under 0.6× the
    error of the same law without it, for both laws, and lap 3's mean pressure lies within
    10 % of lap 1's (without the notch the first lap rings and the laps differ by 12 %)."""
    from puj.experiments import paths
    from puj.experiments._closed_loop import Plant

    path = CONFIGS / "arms" / "taper4.toml"
    on = puj.Config.load(path)
    assert on.section("controller")["feedforward_notch_hz"] > 0
    off = on.merged("[controller]\nfeedforward_notch_hz = 0.0\n")
    circle = next(p for p in paths.programs() if p.name == "circle")
    recorded = paths.record(on, circle)
    for model in ("puj", "baseline"):
        with_notch = paths.track(on, circle, recorded, 0.0, model, Plant())
        without = paths.track(off, circle, recorded, 0.0, model, Plant())
        assert with_notch["rmse_m"] < 0.6 * without["rmse_m"], (model, with_notch, without)
        laps = with_notch["lap_mean_pressure_pa"]
        assert abs(laps[2] / laps[0] - 1) < 0.1, (model, laps)
