"""The ``puj`` command line as a whole: its exit statuses.

Every command is a subprocess of this interpreter (``python -m puj.cli``), bounded in time.
"""

from __future__ import annotations

import puj

from conftest import puj_cli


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
