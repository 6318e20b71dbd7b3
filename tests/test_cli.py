"""The ``puj`` command line as a whole: what ``import puj`` gives, the exit statuses, and a
run that a burst of Ctrl-C cannot upset.

Every command is a subprocess of this interpreter (``python -m puj.cli``), bounded in time.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import puj

from conftest import long_sim_run, puj_cli


def test_import_puj_alone_gives_the_submodules():
    code = (
        "import puj\n"
        "puj.io.Runner, puj.io.Measurement, puj.recording.read, puj.drivers.open_source\n"
        "puj.drivers.natnet.decode, puj.sim.SoftArmSim, puj.registration.register\n"
        "assert 'io' in dir(puj)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(
        [sys.executable, "-c", "import puj; puj.nope"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode != 0 and "has no attribute 'nope'" in r.stderr, r.stderr


def test_bad_input_exits_2_naming_it_without_a_traceback(tmp_path):
    r = puj_cli("run", "--sim", "--target", "0.1,nan,0.5", timeout=60)
    assert r.returncode == 2 and r.stderr.startswith("puj: --target"), r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text(puj.Config.paper_arm().to_toml().replace("hold_s = 0.25", "hold_s = -1"))
    r = puj_cli("run", "--sim", "--config", str(bad), "--target", "0,0,0.6", timeout=60)
    assert r.returncode == 2 and "hold_s" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    r = puj_cli("run", "--sim", "--config", str(tmp_path / "missing.toml"), "--target", "0,0,0.6")
    assert r.returncode == 2 and "missing.toml: no such file" in r.stderr, r.stderr


def test_a_burst_of_ctrl_c_during_puj_run_still_prints_the_summary(tmp_path):
    rec = tmp_path / "run.mcap"
    with long_sim_run(rec) as p:
        time.sleep(0.5)  # well inside the loop
        # Ctrl-C, then more of them while the loop vents, the file closes and the summary
        # prints, until the process is gone.
        deadline = time.monotonic() + 30
        while p.poll() is None and time.monotonic() < deadline:
            p.send_signal(signal.SIGINT)
            time.sleep(0.002)
        stdout, stderr = p.communicate(timeout=30)
    assert "Traceback" not in stderr, stderr
    assert p.returncode == 0, (p.returncode, stdout, stderr)
    assert stdout.startswith("ticks ") and "interrupted: the valves were vented" in stdout, stdout
    assert f"recorded to {rec}" in stdout, stdout
