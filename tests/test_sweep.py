"""`puj sweep`: the same rows on both engines, failures recorded, resume, Ctrl-C, validation.

The sweeps here are small (≤ 12 runs of the quick closed-loop step or of the no-op run); the Ray
instance is local, 2 CPUs, started by the one test that needs it and shut down after it.
"""

import json
import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import puj
from puj import sweep
from puj.io import Runner, SimulatedRig
from puj.sweep.experiments import STEP_METRICS
from puj.sweep.results import read_table

from conftest import PUJ, ROOT, puj_cli, require

STEP_SPEC = """
experiment = "step"
seed = 31
quick = true
[grid]
"controller.kp" = [0.6, 1.0]
tip_mass_kg = [0.0, 0.5, -1.0]  # -1: the rig refuses it, a run that raises
[random]
samples = 2
noise_m = { log_uniform = [1e-4, 5e-4] }
target = { int_uniform = [0, 2] }
[objective]
metric = "settling_time_s"
goal = "min"
[plot]
metrics = ["settling_time_s"]
"""


def write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def exact(rows: list[dict]) -> list[str]:
    """Rows as text with every float by its repr (bit for bit; NaN equal to NaN), without the
    wall time."""
    return [json.dumps({k: v for k, v in r.items() if k != "wall_time_s"}) for r in rows]


@pytest.fixture(scope="module")
def step_direct(tmp_path_factory):
    """The step sweep's rows computed serially in this process, no engine involved."""
    spec = sweep.parse(STEP_SPEC)
    return spec, [sweep.execute(t) for t in spec.tasks()]


@pytest.mark.ray
def test_local_and_ray_give_the_rows_of_a_direct_serial_run(tmp_path, step_direct):
    ray = require("ray")
    spec, direct = step_direct
    assert len(direct) == 12
    assert [r["status"] for r in direct].count("ok") == 8
    assert len({r["seed"] for r in direct}) == 12  # every run its own seed
    path = write(tmp_path, STEP_SPEC)
    local = sweep.run(path, tmp_path / "local", workers=2, progress=False, plots=False)
    assert local["complete"] and local["status"] == {"ok": 8, "error": 4}
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    try:
        on_ray = sweep.run(path, tmp_path / "ray", engine="ray", progress=False, plots=False)
    finally:
        ray.shutdown()
    assert on_ray["complete"] and on_ray["engine"] == "ray"
    a, b = read_table(tmp_path / "local"), read_table(tmp_path / "ray")
    assert exact(a) == exact(b)
    # ... and both equal the serial in-process rows (the table's columns from the row dicts).
    flat = [
        {
            "index": r["index"],
            "seed": r["seed"],
            "status": r["status"],
            "error": r["error"],
            **r["params"],
            **{m: r["metrics"].get(m) for m in STEP_METRICS},
        }
        for r in direct
    ]
    assert exact(a) == exact(flat)
    # The noise differs between runs, so equal rows are not equal by accident.
    assert len({r["final_error_m"] for r in a if r["status"] == "ok"}) == 8


def test_step_measures_what_the_runner_does_on_the_simulated_rig(step_direct):
    spec, direct = step_direct
    k = next(i for i, r in enumerate(direct) if r["params"]["tip_mass_kg"] == 0.5)
    task, row = spec.tasks()[k], direct[k]
    assert row["status"] == "ok"
    p = task.experiment_params
    cfg = puj.Config.paper_arm().merged(
        f"[controller]\nkp = {task.params['controller.kp']!r}\n"
        f"[estimation]\nposition_noise_m = {p['noise_m']!r}\n"
    )
    from puj.experiments.reach import targets

    goal = targets(cfg, 3, seed=2026)[0][p["target"]]
    rig = SimulatedRig(
        cfg,
        tip_mass_kg=p["tip_mass_kg"],
        noise_m=p["noise_m"],
        latency_s=0.01,
        capture_hz=120.0,
        seed=task.seed,
    )
    report = Runner(cfg, rig, rig).run(goal, 12.0 / 3)
    tr = report.trace
    err = np.linalg.norm(tr["true_tip_m"] - tr["target_m"], axis=1)
    assert row["metrics"]["final_error_m"] == err[-1]
    assert row["metrics"]["initial_error_m"] == pytest.approx(
        np.linalg.norm(goal - tr["true_tip_m"][0])
    )
    assert row["metrics"]["ringing_m"] == pytest.approx(
        np.ptp(err[tr["time_s"] >= tr["time_s"][-1] - 2 / 3])
    )


def test_step_runs_the_cameras_at_the_rate_it_is_given():
    """``capture_hz`` reaches the rig: each run's final error is that of a runner on a rig with
    that frame rate, and the two rates differ."""
    spec = sweep.parse(
        'experiment = "step"\nseed = 5\nquick = true\n[grid]\ncapture_hz = [0.0, 120.0]\n'
    )
    rows = [sweep.execute(t) for t in spec.tasks()]
    cfg = puj.Config.paper_arm().merged("[estimation]\nposition_noise_m = 0.0002\n")
    from puj.experiments.reach import targets

    goal = targets(cfg, 3, seed=2026)[0][0]
    finals = []
    for task, row in zip(spec.tasks(), rows, strict=True):
        rig = SimulatedRig(
            cfg,
            noise_m=2e-4,
            latency_s=0.01,
            capture_hz=task.experiment_params["capture_hz"],
            seed=task.seed,
        )
        tr = Runner(cfg, rig, rig).run(goal, 12.0 / 3).trace
        final = np.linalg.norm(tr["true_tip_m"][-1] - tr["target_m"][-1])
        assert row["metrics"]["final_error_m"] == final, task.experiment_params
        finals.append(final)
    assert finals[0] != finals[1]


def test_a_raising_and_a_diverging_run_are_recorded_and_the_sweep_goes_on(tmp_path):
    path = write(
        tmp_path,
        """
experiment = "step"
quick = true
[grid]
"controller.kp" = [0.8, 4.0]
tip_mass_kg = [0.0, -1.0]
[objective]
metric = "final_error_m"
""",
    )
    s = sweep.run(path, tmp_path / "out", workers=1, progress=False, plots=False)
    assert s["complete"] and s["finished"] == 4
    rows = {(r["controller.kp"], r["tip_mass_kg"]): r for r in read_table(tmp_path / "out")}
    assert rows[(0.8, 0.0)]["status"] == "ok" and rows[(0.8, 0.0)]["error"] is None
    for kp in (0.8, 4.0):
        r = rows[(kp, -1.0)]
        assert r["status"] == "error"
        assert "tip_mass_kg" in r["error"] and "ValueError" in r["error"]
        assert r["final_error_m"] is None
    d = rows[(4.0, 0.0)]
    assert d["status"] == "diverged" and "diverged" in d["error"]
    assert d["final_error_m"] > 0.01  # its metrics are kept
    assert s["status"] == {"ok": 1, "error": 2, "diverged": 1}
    # The best point is the only one whose runs all worked; its fragment merges.
    best = (tmp_path / "out" / "best.toml").read_text()
    assert s["best"]["point"] == {"controller.kp": 0.8} and not s["best"]["all_ok"]
    assert "kp = 0.8" in puj.Config.paper_arm().merged(best).to_toml()


NOOP_SPEC = """
experiment = "noop"
seed = 5
[grid]
x = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
[objective]
metric = "draw"
goal = "max"
"""


def test_resume_skips_finished_runs_and_redoes_a_cut_line(tmp_path):
    path = write(tmp_path, NOOP_SPEC)
    full = sweep.run(path, tmp_path / "full", workers=1, progress=False, plots=False)
    assert full["complete"]
    out = tmp_path / "part"
    out.mkdir()
    lines = (tmp_path / "full" / "runs.jsonl").read_text().splitlines(keepends=True)
    # A directory that was stopped after three runs, the fourth line cut half-way.
    for name in ("sweep.json", "spec.toml"):
        (out / name).write_text((tmp_path / "full" / name).read_text())
    (out / "runs.jsonl").write_text("".join(lines[:3]) + lines[3][: len(lines[3]) // 2])
    again = sweep.run(path, out, workers=1, progress=False, plots=False)
    assert again["resumed_from_directory"] == 3 and again["this_invocation"]["runs"] == 3
    assert again["complete"]
    assert exact(read_table(out)) == exact(read_table(tmp_path / "full"))
    kept = (out / "runs.jsonl").read_text().splitlines()
    assert kept[:3] == [ln.rstrip("\n") for ln in lines[:3]]  # not redone
    # Nothing left to do: a third invocation runs nothing.
    third = sweep.run(path, out, workers=1, progress=False, plots=False)
    assert third["resumed_from_directory"] == 6 and third["this_invocation"]["runs"] == 0
    # Another spec in the same directory is refused.
    other = write(tmp_path, NOOP_SPEC.replace("seed = 5", "seed = 6"), "other.toml")
    with pytest.raises(sweep.SpecError, match="another sweep"):
        sweep.run(other, out, workers=1, progress=False)


def test_ctrl_c_stops_cleanly_and_the_rest_resumes(tmp_path):
    # 1 s a run: after the second, ≥ 3 s for the signal to land even on a loaded machine
    # (at 0.4 s a run, all six once finished first under the parallel suite).
    path = write(tmp_path, NOOP_SPEC + "[fixed]\nsleep_s = 1.0\n")
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [*PUJ, "sweep", str(path), "--out", str(out), "--workers", "1"]
    # Ctrl-C as a terminal delivers it, also when this suite was started with SIGINT ignored
    # (a shell's background job): Python then never installs its KeyboardInterrupt handler.
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    journal = out / "runs.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if journal.is_file() and journal.read_text().count("\n") >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, stdout
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] and 2 <= s["finished"] < 6
    assert all(ln.endswith("}") for ln in journal.read_text().splitlines())
    done = s["finished"]
    rest = sweep.run(path, out, workers=1, progress=False, plots=False)
    assert rest["resumed_from_directory"] == done and rest["complete"]


@pytest.mark.parametrize(
    ("key", "named"),
    [
        ('"controller.kpp"', ["controller.kpp", "kpp"]),
        ('"controler.kp"', ["controler.kp", "controler"]),
        ("controller.kpp", ["controller.kpp", "kpp"]),  # unquoted: a nested table
    ],
)
def test_a_bad_dotted_key_is_rejected_before_any_run(tmp_path, key, named):
    path = write(tmp_path, f'experiment = "step"\n[grid]\n{key} = [0.5, 1.0]\n')
    with pytest.raises(sweep.SpecError) as e:
        sweep.run(path, tmp_path / "out", progress=False)
    for n in named:
        assert n in str(e.value)
    assert not (tmp_path / "out").exists()


def test_a_bad_value_in_a_later_run_is_rejected_before_any_run(tmp_path):
    path = write(tmp_path, 'experiment = "noop"\n[grid]\n"controller.kp" = [0.5, 1.0, -2.0]\n')
    with pytest.raises(sweep.SpecError, match=r"run 2 \(controller.kp = -2.0\).*controller.kp"):
        sweep.run(path, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('experiment = "step"\ngird = 1\n', "unknown key 'gird'"),
        ('experiment = "nope"\n', "experiment = 'nope': unknown"),
        ("seed = 1\n", "experiment: give the name"),
        ('experiment = "step"\nseed = -1\n', "seed = -1: expected an integer ≥ 0"),
        ('experiment = "step"\nrepeats = 0\n', "repeats = 0: expected an integer ≥ 1"),
        ('experiment = "step"\n[grid]\ntip_mass = [0.0]\n', "has no parameter 'tip_mass'"),
        ('experiment = "step"\n[grid]\ntip_mass_kg = 0.5\n', "grid.tip_mass_kg: expected a non"),
        ('experiment = "step"\n[grid]\ntip_mass_kg = []\n', "grid.tip_mass_kg: expected a non"),
        (
            'experiment = "step"\n[random]\nsamples = 2\nnoise_m = { log_uniform = [0.0, 1.0] }\n',
            "random.noise_m.log_uniform = [0.0, 1.0]: bounds must be > 0",
        ),
        (
            'experiment = "step"\n[random]\nsamples = 2\nnoise_m = { uniform = [2.0, 1.0] }\n',
            "low bound 2.0 > high bound 1.0",
        ),
        (
            'experiment = "step"\n[random]\nsamples = 2\nnoise_m = { gauss = [2.0, 1.0] }\n',
            "random.noise_m.gauss",
        ),
        (
            'experiment = "step"\n[random]\nnoise_m = { uniform = [1.0, 2.0] }\n',
            "random.samples = 0",
        ),
        (
            'experiment = "step"\n[fixed]\nnoise_m = 0.0\n[grid]\nnoise_m = [0.0]\n',
            "'noise_m' is in both [fixed] and [grid]",
        ),
        (
            'experiment = "step"\n[objective]\nmetric = "speed"\n',
            "objective.metric = 'speed'",
        ),
        ('experiment = "step"\n[objective]\ngoal = "best"\n', "objective.goal = 'best'"),
        ('experiment = "step"\n[plot]\nheatmap = ["a", "b"]\n', "plot.heatmap: 'a' is not"),
        ('experiment = "step"\nconfig = "missing.toml"\n', "config = "),
        ('experiment = "step"\n[grid]\n"controller.kp" = ["fast"]\n', "controller.kp"),
    ],
)
def test_spec_errors_name_the_key(tmp_path, text, message):
    with pytest.raises(sweep.SpecError) as e:
        sweep.parse(text, base_dir=tmp_path)
    assert message in str(e.value)


def test_seeds_and_samples_depend_on_the_spec_seed_and_index_only():
    a = sweep.parse(STEP_SPEC).tasks()
    b = sweep.parse(STEP_SPEC.replace("tip_mass_kg = [0.0, 0.5]", "tip_mass_kg = [0.0, 0.7]"))
    b_tasks = b.tasks()
    assert [t.seed for t in a] == [t.seed for t in b_tasks]
    # The random draws of a sample are the same whatever the grid holds.
    assert [t.params["noise_m"] for t in a] == [t.params["noise_m"] for t in b_tasks]
    c = sweep.parse(STEP_SPEC.replace("seed = 31", "seed = 32")).tasks()
    assert all(x.seed != y.seed for x, y in zip(a, c, strict=True))
    lo, hi = 1e-4, 5e-4
    assert all(lo <= t.params["noise_m"] <= hi for t in a)
    assert {t.params["target"] for t in a} <= {0, 1, 2}


def test_cli_runs_a_sweep_and_writes_plots_and_the_best_fragment(tmp_path):
    spec = write(
        tmp_path,
        'experiment = "noop"\n[grid]\nx = [1.0, 2.0]\n"controller.kp" = [0.5, 0.9]\n'
        '[objective]\nmetric = "x"\ngoal = "max"\n[plot]\nmetrics = ["x"]\n',
    )
    out = tmp_path / "out"
    r = puj_cli("sweep", str(spec), "--out", str(out), "--workers", "1", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert "4/4 runs finished: 4 ok" in r.stdout
    assert {"map.png", "x_vs_x.png", "x_vs_controller.kp.png", "best.toml"} <= {
        p.name for p in out.iterdir()
    }
    # Runs are grouped by their configuration keys: each kp has the median x 1.5 over x = 1, 2.
    s = json.loads((out / "summary.json").read_text())
    assert s["best"]["median"] == 1.5 and s["best"]["runs"] == 2
    frag = (out / "best.toml").read_text()
    kp = s["best"]["point"]["controller.kp"]
    assert f"kp = {kp}" in puj.Config.paper_arm().merged(frag).to_toml()
    assert math.isfinite(s["this_invocation"]["runs_per_minute"])


def test_shipped_sweep_specs_validate():
    for p in sorted((ROOT / "configs" / "sweeps").glob("*.toml")):
        spec = sweep.load(p)
        tasks = spec.tasks()
        assert len(tasks) == spec.n_runs > 1, p


def test_experiment_summaries_become_metrics_without_wall_times():
    from puj.sweep.experiments import flatten_numbers

    summary = {
        "loads": {"0g": {"puj": {"settling_time_s": 2.5, "unsettled_runs": 0}}},
        "settings": {"model": "puj", "targets_m": [[0.1, 0.2, 0.3]], "quick": True},
        "wall_time_s": 12.3,
    }
    assert flatten_numbers(summary) == {
        "loads/0g/puj/settling_time_s": 2.5,
        "loads/0g/puj/unsettled_runs": 0.0,
        "settings/quick": 1.0,
    }
