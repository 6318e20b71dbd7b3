"""The sweep spec: what to run, over which parameters, and how each run is seeded.

A spec is a TOML file (``configs/sweeps/*.toml``; the format is described in
``docs/sweep.md``)::

    experiment = "step"          # a sweep experiment (puj.sweep.experiments.SWEEP_EXPERIMENTS)
                                 # or any of `puj experiment`'s
    seed = 2026                  # every run's seed comes from (seed, run index) only
    repeats = 1                  # runs per point, each with its own seed
    quick = false                # the experiment's quick form
    config = "../paper_arm.toml" # optional base configuration (relative to the spec)

    [fixed]                      # values every run gets
    duration_s = 12.0            # a bare key is an experiment parameter,
    "estimation.method" = "regularized"   # a dotted key a configuration key (section.key)

    [grid]                       # every combination of these lists
    "controller.kp" = [0.4, 0.8, 1.2]
    tip_mass_kg = [0.0, 0.5]

    [random]                     # seeded random samples, combined with every grid point
    samples = 8
    noise_m = { log_uniform = [1e-4, 1e-3] }

    [objective]                  # which run is best (best.toml)
    metric = "settling_time_s"
    goal = "min"                 # or "max"

    [plot]                       # optional: metrics to plot, and the two axes of the heatmaps
    metrics = ["settling_time_s", "ringing_m"]
    heatmap = ["controller.kp", "tip_mass_kg"]

Every run's configuration is built with :meth:`puj.Config.merged` and validated by the core
before anything runs, so an unknown or out-of-range key is an error naming it.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
import sys
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._core import Config
from .experiments import Experiment, get_experiment

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

TOP_KEYS = {
    "experiment",
    "seed",
    "repeats",
    "quick",
    "config",
    "fixed",
    "grid",
    "random",
    "objective",
    "plot",
}
DISTRIBUTIONS = ("uniform", "log_uniform", "int_uniform", "normal", "choice")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*$")


class SpecError(ValueError):
    """A sweep spec that cannot run; the message names the key (and run) at fault."""


@dataclass(frozen=True)
class Task:
    """One run, as a worker receives it: everything it needs, nothing from the worker."""

    index: int
    seed: int
    experiment: str
    quick: bool
    params: dict[str, Any]  # the varied and fixed values, config keys and experiment parameters
    experiment_params: dict[str, Any]  # every experiment parameter, defaults filled in
    config_toml: str  # the run's whole configuration, validated
    workdir: str | None = None  # where an experiment that writes files writes them


@dataclass
class Spec:
    """A parsed, validated sweep spec (see the module docs)."""

    experiment: str
    seed: int
    repeats: int
    quick: bool
    base_config: Config
    base_config_path: str | None
    fixed: dict[str, Any]
    grid: dict[str, list[Any]]
    samples: int
    random: dict[str, dict[str, Any]]
    objective_metric: str | None
    objective_goal: str
    plot_metrics: list[str]
    heatmap: list[str] | None
    text: str = ""
    source: str = ""
    _experiment: Experiment | None = field(default=None, repr=False)
    _configs: dict[tuple[str, str], str] = field(default_factory=dict, repr=False)

    @property
    def exp(self) -> Experiment:
        if self._experiment is None:
            self._experiment = get_experiment(self.experiment)
        return self._experiment

    @property
    def varied(self) -> list[str]:
        """The keys that change between runs: grid keys, then random keys."""
        return [*self.grid, *self.random]

    @property
    def config_keys(self) -> list[str]:
        return [k for k in [*self.fixed, *self.varied] if "." in k]

    @property
    def n_runs(self) -> int:
        points = math.prod(len(v) for v in self.grid.values()) if self.grid else 1
        return points * max(self.samples, 1) * self.repeats

    def digest(self) -> str:
        """Identifies the list of runs (not the plots or objective): resuming needs it equal."""
        ident = {
            "experiment": self.experiment,
            "seed": self.seed,
            "repeats": self.repeats,
            "quick": self.quick,
            "config": self.base_config.to_toml(),
            "fixed": self.fixed,
            "grid": self.grid,
            "samples": self.samples,
            "random": self.random,
        }
        blob = json.dumps(ident, sort_keys=True, default=repr).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def tasks(self, workdir: Path | None = None) -> list[Task]:
        """Every run, its configuration built and validated: raises :class:`SpecError` naming
        the run and its values before anything has run."""
        grid_points = list(itertools.product(*self.grid.values())) if self.grid else [()]
        samples = [self.sample(i) for i in range(self.samples)] if self.samples else [{}]
        fixed_cfg = {k: v for k, v in self.fixed.items() if "." in k}
        fixed_par = {k: v for k, v in self.fixed.items() if "." not in k}
        out: list[Task] = []
        index = 0
        for point in grid_points:
            for sample in samples:
                values = {**dict(zip(self.grid, point, strict=True)), **sample}
                for _ in range(self.repeats):
                    params = {**self.fixed, **values}
                    cfg_vals = {**fixed_cfg, **{k: v for k, v in values.items() if "." in k}}
                    par = {**fixed_par, **{k: v for k, v in values.items() if "." not in k}}
                    exp_params = {**self.exp.defaults, **par}
                    config = self._config_for(index, exp_params, cfg_vals)
                    wd = None
                    if workdir is not None and self.exp.writes_files:
                        wd = str(workdir / f"run-{index:06d}")
                    out.append(
                        Task(
                            index=index,
                            seed=run_seed(self.seed, index),
                            experiment=self.experiment,
                            quick=self.quick,
                            params=params,
                            experiment_params=exp_params,
                            config_toml=config,
                            workdir=wd,
                        )
                    )
                    index += 1
        return out

    def _config_for(self, index: int, params: dict[str, Any], cfg: dict[str, Any]) -> str:
        defaults = self.exp.config_defaults(params)
        text = fragment(cfg) if cfg else ""
        cached = self._configs.get((defaults, text))
        if cached is not None:
            return cached
        config = self.base_config
        try:
            if defaults:
                config = config.merged(defaults)
            if cfg:
                config = config.merged(text)
        except ValueError as e:
            shown = ", ".join(f"{k} = {_show(v)}" for k, v in cfg.items())
            raise SpecError(f"run {index} ({shown}): {_core_message(e)}") from None
        self._configs[(defaults, text)] = config.to_toml()
        return self._configs[(defaults, text)]

    def sample(self, i: int) -> dict[str, Any]:
        """The random values of sample ``i``: each key drawn from its own stream of
        (seed, sample index, key), so adding a key does not change the others."""
        out: dict[str, Any] = {}
        for key, dist in self.random.items():
            ss = np.random.SeedSequence(self.seed, spawn_key=(1, i, zlib.crc32(key.encode())))
            out[key] = _draw(np.random.default_rng(ss), dist)
        return out


def run_seed(spec_seed: int, index: int) -> int:
    """The seed of run ``index``: a 63-bit integer from (spec seed, index) only."""
    state = np.random.SeedSequence(spec_seed, spawn_key=(0, index)).generate_state(2, np.uint32)
    return int((int(state[0]) << 31) ^ int(state[1]))


def _draw(rng: np.random.Generator, dist: dict[str, Any]) -> Any:
    ((kind, arg),) = dist.items()
    if kind == "uniform":
        return float(rng.uniform(arg[0], arg[1]))
    if kind == "log_uniform":
        return float(math.exp(rng.uniform(math.log(arg[0]), math.log(arg[1]))))
    if kind == "int_uniform":
        return int(rng.integers(arg[0], arg[1], endpoint=True))
    if kind == "normal":
        return float(rng.normal(arg[0], arg[1]))
    return arg[int(rng.integers(len(arg)))]  # choice


def fragment(values: dict[str, Any]) -> str:
    """A TOML fragment for :meth:`puj.Config.merged` from dotted keys, one table per section:
    ``{"controller.kp": 1.2}`` → ``[controller]\\nkp = 1.2\\n``."""
    sections: dict[str, list[str]] = {}
    for key, value in values.items():
        section, _, leaf = key.rpartition(".")
        sections.setdefault(section, []).append(f"{leaf} = {toml_value(value)}")
    return "".join(f"[{s}]\n" + "\n".join(lines) + "\n" for s, lines in sections.items())


def toml_value(v: Any) -> str:
    """A Python value as a TOML value (floats exactly, by their shortest repr)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _core_message(e: Exception) -> str:
    """The core's configuration error without the excerpt of its merged TOML text (whose line
    numbers are not the spec's): ``config: unknown field `kpp`, expected one of ...``."""
    text = str(e)
    if "TOML parse error" not in text:
        return text
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("|")]
    head = text.split(":", 1)[0] if text.startswith("config:") else ""
    return (f"{head}: " if head else "") + lines[-1].strip()


def _show(v: Any) -> str:
    return toml_value(v) if isinstance(v, bool | int | float | str | list | tuple) else repr(v)


def _flatten(table: dict[str, Any], where: str, leaf: Any) -> dict[str, Any]:
    """``{"controller": {"kp": [..]}}`` → ``{"controller.kp": [..]}``; ``leaf(v)`` tells a
    value from a nested table."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if isinstance(v, dict) and not leaf(v):
            for kk, vv in _flatten(v, f"{where}.{k}", leaf).items():
                out[f"{k}.{kk}"] = vv
        else:
            out[k] = v
    for k in out:
        if not all(_KEY.match(part) for part in k.split(".")):
            raise SpecError(f"{where}: key {k!r} is not a bare or dotted TOML key")
    return out


def _is_dist(v: dict[str, Any]) -> bool:
    return len(v) == 1 and next(iter(v)) in DISTRIBUTIONS


def load(path: str | Path) -> Spec:
    """Reads and validates a spec file (see :func:`parse`)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise SpecError(f"sweep spec {path}: {e.strerror or e}") from None
    return parse(text, base_dir=path.parent, source=str(path))


def parse(text: str, base_dir: Path | None = None, source: str = "<spec>") -> Spec:
    """Parses and validates a spec; every error names the key and, for values, the bound."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{source}: {e}") from None
    unknown = sorted(set(raw) - TOP_KEYS)
    if unknown:
        raise SpecError(
            f"{source}: unknown key {unknown[0]!r}; expected one of {', '.join(sorted(TOP_KEYS))}"
        )
    name = raw.get("experiment")
    if not isinstance(name, str):
        raise SpecError(f"{source}: experiment: give the name of an experiment (a string)")
    try:
        exp = get_experiment(name)
    except ValueError as e:
        raise SpecError(f"{source}: {e}") from None
    seed = _int(raw.get("seed", 0), "seed", source, lo=0)
    repeats = _int(raw.get("repeats", 1), "repeats", source, lo=1)
    quick = raw.get("quick", False)
    if not isinstance(quick, bool):
        raise SpecError(f"{source}: quick = {quick!r}: expected true or false")

    cfg_path = raw.get("config")
    if cfg_path is None:
        base = Config.paper_arm()
    else:
        if not isinstance(cfg_path, str):
            raise SpecError(f"{source}: config: expected a path (string)")
        p = Path(cfg_path)
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        cfg_path = str(p)
        try:
            base = Config.load(p)
        except (ValueError, OSError) as e:
            raise SpecError(f"{source}: config = {cfg_path!r}: {e}") from None

    fixed = _flatten(_table(raw, "fixed", source), "fixed", lambda v: False)
    grid = _flatten(_table(raw, "grid", source), "grid", lambda v: False)
    for k, v in grid.items():
        if not isinstance(v, list) or not v:
            raise SpecError(f"{source}: grid.{k}: expected a non-empty list of values")
    rnd = dict(_table(raw, "random", source))
    samples = _int(rnd.pop("samples", 0), "random.samples", source, lo=0)
    dists = _flatten(rnd, "random", _is_dist)
    for k, v in dists.items():
        _check_dist(k, v, source)
    if dists and samples == 0:
        raise SpecError(f"{source}: random: {len(dists)} keys but random.samples = 0 (give ≥ 1)")

    seen: dict[str, str] = {}
    for where, keys in (("fixed", fixed), ("grid", grid), ("random", dists)):
        for k in keys:
            if k in seen:
                raise SpecError(f"{source}: {k!r} is in both [{seen[k]}] and [{where}]")
            seen[k] = where
            if "." not in k and k not in exp.defaults:
                known = ", ".join(sorted(exp.defaults)) or "none"
                raise SpecError(
                    f"{source}: {where}.{k}: experiment {name!r} has no parameter {k!r} "
                    f"(its parameters: {known}; configuration keys are dotted, section.key)"
                )

    # Each configuration key alone, with its first value, so an unknown one is named.
    for k in seen:
        if "." not in k:
            continue
        first = fixed[k] if k in fixed else grid[k][0] if k in grid else None
        if first is None:
            d = dists[k]
            first = next(iter(d.values()))[0]
        try:
            base.merged(fragment({k: first}))
        except (ValueError, TypeError) as e:
            raise SpecError(
                f"{source}: [{seen[k]}] configuration key {k!r}: {_core_message(e)}"
            ) from None

    obj = _table(raw, "objective", source)
    bad = sorted(set(obj) - {"metric", "goal"})
    if bad:
        raise SpecError(f"{source}: objective: unknown key {bad[0]!r}; expected metric, goal")
    metric = obj.get("metric")
    goal = obj.get("goal", "min")
    if goal not in ("min", "max"):
        raise SpecError(f'{source}: objective.goal = {goal!r}: expected "min" or "max"')
    if metric is not None and exp.metrics is not None and metric not in exp.metrics:
        raise SpecError(
            f"{source}: objective.metric = {metric!r}: experiment {name!r} reports "
            f"{', '.join(exp.metrics)}"
        )
    plot = _table(raw, "plot", source)
    bad = sorted(set(plot) - {"metrics", "heatmap"})
    if bad:
        raise SpecError(f"{source}: plot: unknown key {bad[0]!r}; expected metrics, heatmap")
    plot_metrics = list(plot.get("metrics", [metric] if metric else []))
    for m in plot_metrics:
        if exp.metrics is not None and m not in exp.metrics:
            raise SpecError(
                f"{source}: plot.metrics: {m!r} is not a metric of {name!r} "
                f"({', '.join(exp.metrics)})"
            )
    heatmap = plot.get("heatmap")
    if heatmap is not None:
        if not (isinstance(heatmap, list) and len(heatmap) == 2):
            raise SpecError(f"{source}: plot.heatmap: expected two varied keys [x, y]")
        for k in heatmap:
            if k not in grid and k not in dists:
                raise SpecError(f"{source}: plot.heatmap: {k!r} is not a [grid] or [random] key")

    spec = Spec(
        experiment=name,
        seed=seed,
        repeats=repeats,
        quick=quick,
        base_config=base,
        base_config_path=cfg_path,
        fixed=fixed,
        grid=grid,
        samples=samples,
        random=dists,
        objective_metric=metric,
        objective_goal=goal,
        plot_metrics=plot_metrics,
        heatmap=heatmap,
        text=text,
        source=source,
        _experiment=exp,
    )
    return spec


def _table(raw: dict[str, Any], key: str, source: str) -> dict[str, Any]:
    v = raw.get(key, {})
    if not isinstance(v, dict):
        raise SpecError(f"{source}: {key}: expected a table [{key}]")
    return v


def _int(v: Any, key: str, source: str, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise SpecError(f"{source}: {key} = {v!r}: expected an integer ≥ {lo}")
    return v


def _check_dist(key: str, dist: Any, source: str) -> None:
    where = f"{source}: random.{key}"
    if not isinstance(dist, dict) or not _is_dist(dist):
        raise SpecError(
            f"{where}: expected one of {{ {' | '.join(f'{d} = [..]' for d in DISTRIBUTIONS)} }}"
        )
    ((kind, arg),) = dist.items()
    if not isinstance(arg, list) or not arg:
        raise SpecError(f"{where}.{kind}: expected a non-empty list")
    if kind == "choice":
        return
    if len(arg) != 2 or not all(
        isinstance(a, int | float) and not isinstance(a, bool) and math.isfinite(a) for a in arg
    ):
        raise SpecError(f"{where}.{kind} = {arg!r}: expected two finite numbers")
    lo, hi = arg
    if kind == "normal":
        if hi < 0:
            raise SpecError(f"{where}.normal = {arg!r}: the standard deviation {hi} is < 0")
        return
    if lo > hi:
        raise SpecError(f"{where}.{kind} = {arg!r}: low bound {lo} > high bound {hi}")
    if kind == "log_uniform" and lo <= 0:
        raise SpecError(f"{where}.log_uniform = {arg!r}: bounds must be > 0")
    if kind == "int_uniform" and not all(isinstance(a, int) for a in arg):
        raise SpecError(f"{where}.int_uniform = {arg!r}: bounds must be integers")
