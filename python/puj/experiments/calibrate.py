"""``puj calibrate`` on the simulated arm: :mod:`puj.calibration` run through the simulated
motion capture and valves of the closed-loop experiments."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import puj
from puj.calibration import Excitation, calibrate, to_toml

from ._closed_loop import Plant


def run(out: Path, quick: bool = False, config: Path | None = None) -> dict[str, Any]:
    """Calibrates the simulated arm and writes the fragment to ``out`` (a .toml file)."""
    cfg = puj.Config.load(config) if config else puj.Config.paper_arm()
    exc = Excitation(settle_s=4.0, average_s=0.5) if quick else Excitation()
    plant = Plant().arm(cfg, 0.0)
    result = calibrate(cfg, plant, plant, plant, exc)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(to_toml(result["stiffness"]))
    # The fragment must load: this validates it like a configuration file.
    cfg.merged(out.read_text())
    return result
