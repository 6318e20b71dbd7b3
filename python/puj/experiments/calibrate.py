"""``puj calibrate``: :mod:`puj.calibration` on the simulated rig (``--sim``) or on the
``[mocap]``/``[valves]`` drivers, both through the shared runner, and what it writes: the
``[controller] stiffness`` fragment and a report (Markdown + PNG: the measured against the
fitted response per segment)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

import puj
from puj.calibration import COMPONENTS, STIFFNESS, Excitation, calibrate, to_toml
from puj.settle import Settling

from ..io import SimulatedRig


def excitation(quick: bool, settle_timeout_s: float = 30.0) -> Excitation:
    """The default steps, or one level only (``quick``)."""
    st = Settling(timeout_s=settle_timeout_s)
    return Excitation(levels=(0.3,), settling=st) if quick else Excitation(settling=st)


def run(
    out: Path,
    quick: bool = False,
    config: Path | None = None,
    *,
    sim: bool = True,
    record: Path | None = None,
    report_dir: Path | None = None,
    settle_timeout_s: float = 30.0,
    progress: bool = False,
) -> dict[str, Any]:
    """Calibrates and writes the fragment to ``out`` (a .toml file), and the report to
    ``report_dir`` (``calibration.md``, ``calibration.png``) when given. ``sim``: the rig of
    ``puj run --sim`` (simulated time); otherwise the drivers of the config (wall clock), vented
    and released on every way out."""
    cfg = puj.Config.load(config) if config else puj.Config.paper_arm()
    exc = excitation(quick, settle_timeout_s)
    say = (lambda s: print(s, flush=True)) if progress else None
    t0 = time.monotonic()
    if sim:
        rig = SimulatedRig.for_sim_run(cfg)
        result = calibrate(cfg, rig, rig, rig, exc, record=record, report=say)
    else:
        from ..cli.run import open_devices

        source, valves = open_devices(cfg)
        try:
            result = calibrate(cfg, source, valves, None, exc, record=record, report=say)
        finally:
            try:
                valves.close()  # vents (again) and releases the device
            finally:
                close = getattr(source, "close", None)
                if close is not None:
                    close()
        result["vent_attempts"] = valves.vent_attempts
    result["wall_time_s"] = time.monotonic() - t0
    result["config"] = cfg
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        to_toml(result["stiffness"], result["stderr"], result["coupling"], result["first_mode"])
    )
    # The fragment must load: this validates it like a configuration file.
    cfg.merged(out.read_text())
    if report_dir is not None:
        result["written"] = write_report(Path(report_dir), result, sim=sim)
    return result


def write_report(out: Path, result: dict[str, Any], sim: bool) -> list[Path]:
    """``calibration.md`` (the table) and ``calibration.png`` (per segment and component: the
    measured Δx against the torque, and the fitted line)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    f = result["fit"]
    k, se = f.stiffness, f.stderr
    n = k.shape[0]
    lines = [
        "# Stiffness calibration",
        "",
        f"{'Simulated arm' if sim else 'Drivers'}; {result['steps']} steps, "
        f"{result['wall_time_s']:.0f} s.",
        "",
        "| segment | "
        + " | ".join(f"{s} ± se" for s in STIFFNESS)
        + " | residual (mrad, mrad, mm) | R² |",
        "|---|---|---|---|---|---|",
    ]
    for s in range(n):
        cells = [f"{k[s, j]:.4g} ± {se[s, j]:.2g}" for j in range(3)]
        r = f.residual[s] * 1e3
        res = f"{r[0]:.2f}, {r[1]:.2f}, {r[2]:.3f}"
        r2 = ", ".join(f"{v:.4f}" for v in f.r2[s])
        lines.append(f"| {s + 1} | " + " | ".join(cells) + f" | {res} | {r2} |")
    lines += ["", "Units: N·m/rad, N·m/rad, N/m. ![measured and fitted](calibration.png)", ""]
    coupling = result["coupling"]
    if len(coupling) > 1:
        lines += [
            "Bending coupling between segments (N·m/rad; `controller.bending_coupling`):",
            "",
            "| segment | " + " | ".join(str(j + 1) for j in range(n)) + " |",
            "|---|" + "---|" * n,
            *(
                f"| {i + 1} | " + " | ".join(f"{v:.4g}" for v in row) + " |"
                for i, row in enumerate(coupling)
            ),
            "",
        ]
    mode = result["first_mode"]
    if mode is not None:
        lines += [
            f"First mode (the steps' ringing, {mode.steps} steps): {mode.hz:.3f} Hz, damping "
            f"ratio {mode.zeta:.3f}; `controller.feedforward_notch_hz`.",
            "",
        ]
    md = out / "calibration.md"
    md.write_text("\n".join(lines))

    held = [h for h in result["held"] if h.step.key[0] is not None]
    xs = np.array([h.coords for h in held]) - result["rest"]
    tau = result["torques"]
    fig, axes = plt.subplots(n, 3, figsize=(10, 2.4 * n + 0.6), squeeze=False)
    for s in range(n):
        for j in range(3):
            ax = axes[s, j]
            mine = np.array([h.step.key[0] == s for h in held])
            if j == 2:
                mine &= np.array([h.step.key[1] == 2 for h in held])
            t, x = tau[mine, s, j], xs[mine, s, j]
            scale = 1e3
            ax.plot(t, x * scale, "o", ms=4, label="measured")
            grid = np.linspace(min(0.0, t.min(initial=0.0)), max(0.0, t.max(initial=0.0)), 10)
            ax.plot(grid, grid / k[s, j] * scale, "-", lw=1, label="fitted")
            ax.set_xlabel(f"{COMPONENTS[j]} ({'N' if j == 2 else 'N·m'})", fontsize=8)
            ax.set_ylabel(f"seg {s + 1} Δ{('θ1', 'θ2', 'd')[j]} ({'mm' if j == 2 else 'mrad'})")
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    png = out / "calibration.png"
    fig.savefig(png, dpi=100)
    plt.close(fig)
    return [md, png]
