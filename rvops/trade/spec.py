"""Trade-study descriptions: TOML → a validated, immutable :class:`TradeSpec` (docs/trade.md).

A trade names a base scenario, fixed dotted-key overrides, the swept parameters (lists or
ranges, Cartesian product or zipped), Monte Carlo seeds per point, the metrics to keep, the
batch size and the analysis options. Everything the workers need (the parsed base scenario
document included) travels inside the spec, so workers on other machines need no files.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rvops.config.limits import MAX_BATCH_SIZE, MAX_SEED, MAX_TASKS
from rvops.config.table import (
    Problem,
    TableReader,
    did_you_mean,
    expect_integer,
    expect_number,
    expect_string,
    show,
)
from rvops.config.toml_file import read_toml
from rvops.errors import ConfigError
from rvops.replay.options import ANALYSIS_MODELS, AnalysisModel
from rvops.sim.scenario import Scenario, scenario_from_dict

MODES = ("sweep", "fault_validation")
COMBINES = ("product", "zip")
RANGE_DIGITS = 12  # range values are rounded so 0.1-steps give 0.3, not 0.30000000000000004

# Metrics a sweep row can keep: scalar fields of run.summary.json (DESIGN.md) and of the
# total-probability formulas, plus what the simulation itself knows (prefixed ``sim_``).
SUMMARY_METRICS = (
    "total_collision_probability",
    "peak_pc",
    "peak_pc_time_s",
    "peak_pc_unarmed",
    "time_on_collision_trajectory_s",
    "first_caution_time_s",
    "first_warning_time_s",
    "abort_time_s",
    "captured_time_s",
    "epochs",
    "measurements",
    "rejected_measurements",
    "rejected_fix_fraction",
    "nav_degraded_time_s",
    "abort_recommendation_count",
    "risk_window_epochs",
)
FORMULA_METRICS = ("goggin_eq12", "breger_eq21_exact", "breger_eq22_overbound")
SIM_METRICS = ("sim_capture_time_s", "sim_fault_time_s", "sim_burns", "sim_collided")
METRICS = SUMMARY_METRICS + FORMULA_METRICS + SIM_METRICS
DEFAULT_METRICS = (
    "total_collision_probability",
    "breger_eq21_exact",
    "peak_pc",
    "time_on_collision_trajectory_s",
    "captured_time_s",
)


@dataclass(frozen=True)
class Parameter:
    """One swept dotted key of the scenario and its values."""

    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class FaultValidation:
    """Options of the fault Monte Carlo (mode = "fault_validation")."""

    draw_seed_offset: int = 1_000_003  # fault-epoch draws use seed + offset (own stream)
    fault_delay_s: float = 1e-3  # fault just after observation j: its burn is executed


@dataclass(frozen=True)
class TradeSpec:
    source: str  # trade file name, for messages
    name: str
    base_path: str  # the base scenario file, as resolved (for messages)
    base_document: dict = field(repr=False)  # its parsed TOML
    fixed: dict = field(default_factory=dict)  # dotted overrides applied to every task
    parameters: tuple[Parameter, ...] = ()
    combine: str = "product"
    seeds: tuple[int, ...] = (0,)
    metrics: tuple[str, ...] = DEFAULT_METRICS
    batch_size: int | None = None  # None: chosen from the task and worker counts
    mode: str = "sweep"
    analysis_model: AnalysisModel = "simplified"
    analysis: dict = field(default_factory=dict)  # AnalysisConfig keys
    fault_validation: FaultValidation | None = None

    @property
    def parameter_keys(self) -> tuple[str, ...]:
        return tuple(p.key for p in self.parameters)

    def points(self) -> list[dict[str, Any]]:
        """Every swept point as {dotted key: value}, in a stable order."""
        if not self.parameters:
            return [{}]
        values = [p.values for p in self.parameters]
        combos = itertools.product(*values) if self.combine == "product" else zip(*values)
        return [dict(zip(self.parameter_keys, c)) for c in combos]

    def fingerprint(self) -> str:
        """Hash of everything that changes a task's result except the point and the seed
        (base scenario, fixed overrides, analysis, mode, metrics): a resume must match it."""
        payload = {
            "base": self.base_document,
            "fixed": self.fixed,
            "mode": self.mode,
            "analysis_model": self.analysis_model,
            "analysis": self.analysis,
            "metrics": list(self.metrics),
            "fault_validation": None
            if self.fault_validation is None
            else vars(self.fault_validation),
        }
        return _hash(payload)


def _hash(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def point_id(point: dict[str, Any]) -> str:
    """Identity of a swept point: hash of its parameters."""
    return _hash(point)


def task_id(point: dict[str, Any], seed: int) -> str:
    """Identity of a task: hash of its point parameters and its seed (resume key)."""
    return _hash({"point": point, "seed": int(seed)})


# ------------------------------------------------------------------------ loading


def load_trade(path: str | Path) -> TradeSpec:
    """Read and validate a trade TOML; the base scenario path is relative to the trade file."""
    path = Path(path)
    return trade_from_dict(read_toml(path, "trade"), source=str(path), folder=path.parent)


def trade_from_dict(doc: dict, source: str = "<trade>", folder: Path | None = None) -> TradeSpec:
    top = TableReader(doc, source)
    t = top.child("trade")
    name = t.string("name", Path(source).stem)
    base_path, base_doc = _base(t, folder or Path.cwd())
    mode = t.string("mode", "sweep", MODES)
    combine = t.string("combine", "product", COMBINES)
    seeds = _seeds(t)
    metrics = t.get("metrics", _metric_list, DEFAULT_METRICS)
    batch = t.integer("batch_size", None, min_value=1, max_value=MAX_BATCH_SIZE)
    t.finish()
    fixed = _flatten(top.child("set", {}).data)
    parameters = _parameters(top.child("sweep", {}))
    _check_zip(parameters, combine, top)
    model, analysis = _analysis(top.child("analysis", {}))
    fv = _fault_validation(top, mode)
    top.finish()
    spec = TradeSpec(
        source=Path(source).name,
        name=name,
        base_path=str(base_path),
        base_document=base_doc,
        fixed=fixed,
        parameters=parameters,
        combine=combine,
        seeds=seeds,
        metrics=metrics,
        batch_size=batch,
        mode=mode,
        analysis_model=model,
        analysis=analysis,
        fault_validation=fv,
    )
    n_points = len(spec.points())
    if n_points * len(seeds) > MAX_TASKS:
        top.fail(
            "[sweep]",
            f"{n_points} points x {len(seeds)} seeds = {n_points * len(seeds)} tasks, more than "
            f"the limit of {MAX_TASKS}",
        )
    _check_first_point(spec, top)
    return spec


def _base(t: TableReader, folder: Path) -> tuple[Path, dict]:
    base = (folder / t.string("base", nonempty=True)).resolve()
    try:
        doc = read_toml(base, "scenario")
    except ConfigError as exc:
        t.fail("base", str(exc))
    doc.setdefault("run", {})
    if isinstance(doc["run"], dict):
        doc["run"].setdefault("name", base.stem)
    return base, doc


def _seeds(t: TableReader) -> tuple[int, ...]:
    start = t.integer("seed_start", 0, min_value=0, max_value=MAX_SEED)
    if isinstance(t.raw("seeds", 1), list):
        return t.get("seeds", _seed_list)
    count = t.integer("seeds", 1, min_value=1, max_value=min(MAX_TASKS, MAX_SEED - start + 1))
    return tuple(range(start, start + count))


def _seed_list(values: list) -> tuple[int, ...]:
    if not values:
        raise Problem("expected a count or a non-empty list of seeds, got []")
    seeds = tuple(expect_integer(v, low=0, high=MAX_SEED) for v in values)
    if len(set(seeds)) != len(seeds):
        raise Problem(f"repeated seed in the list {show(values)}")
    return seeds


def _metric_list(values) -> tuple[str, ...]:
    if not isinstance(values, list) or not values:
        raise Problem(f"expected a non-empty list of metric names, got {show(values)}")
    for m in values:
        if expect_string(m) not in METRICS:
            raise Problem(
                f"unknown metric {show(m)}{did_you_mean(m, METRICS)} (known: {', '.join(METRICS)})"
            )
    return tuple(dict.fromkeys(values))


def _flatten(table: dict, prefix: str = "") -> dict:
    """TOML parses unquoted a.b = 1 as nested tables; both spellings mean the dotted key."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and not _is_range(v):
            out |= _flatten(v, key)
        else:
            out[key] = v
    return out


def _is_range(v: Any) -> bool:
    return isinstance(v, dict) and "start" in v and "stop" in v


def _parameters(sweep: TableReader) -> tuple[Parameter, ...]:
    params = []
    for key, spec in _flatten(sweep.data).items():
        try:
            params.append(Parameter(key, _values(spec)))
        except Problem as exc:
            sweep.fail(json.dumps(key), str(exc))
    return tuple(params)


def _values(spec: Any) -> tuple[Any, ...]:
    """A list of values and/or range tables, concatenated; a lone range table."""
    items = spec if isinstance(spec, list) else [spec]
    out: list[Any] = []
    for item in items:
        if _is_range(item):
            out.extend(_range(item))
        elif isinstance(item, dict):
            raise Problem(f"a range needs start and stop, got {show(item)}")
        else:
            out.append(item)
    if not out:
        raise Problem("no values")
    if len(out) > MAX_TASKS:
        raise Problem(f"{len(out)} values, more than the limit of {MAX_TASKS}")
    if len({json.dumps(v, sort_keys=True, default=str) for v in out}) != len(out):
        raise Problem("repeated value in the sweep (ranges overlap?)")
    return tuple(out)


def _range(r: dict) -> list[float | int]:
    """{start, stop, step} (stop included when on the grid) or {start, stop, num} (linspace)."""
    unknown = sorted(set(r) - {"start", "stop", "step", "num"})
    if unknown:
        raise Problem(f"unknown range key {unknown[0]!r} (known: start, stop, step, num)")
    start, stop = (_range_number(r, name) for name in ("start", "stop"))
    if ("step" in r) == ("num" in r):
        raise Problem("a range needs exactly one of step or num")
    if "num" in r:
        num = _range_number(r, "num", integer=True, low=2, high=MAX_TASKS)
        return [round(start + (stop - start) * k / (num - 1), RANGE_DIGITS) for k in range(num)]
    step = _range_number(r, "step", low=0.0, low_open=True)
    if stop < start:
        raise Problem(f"range stop {stop} < start {start}")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_TASKS:
        raise Problem(f"range has {count} values, more than the limit of {MAX_TASKS}")
    as_int = all(isinstance(r[k], int) for k in ("start", "stop", "step"))
    return [
        start + k * step if as_int else round(start + k * step, RANGE_DIGITS) for k in range(count)
    ]


def _range_number(r: dict, name: str, integer: bool = False, **bounds):
    try:
        if integer:
            return expect_integer(r[name], **bounds)
        value = expect_number(r[name], **bounds)
    except Problem as exc:
        raise Problem(f"range {name}: {exc}") from None
    return int(r[name]) if isinstance(r[name], int) else value


def _check_zip(params: tuple[Parameter, ...], combine: str, top: TableReader) -> None:
    if combine != "zip" or not params:
        return
    lengths = {p.key: len(p.values) for p in params}
    if len(set(lengths.values())) > 1:
        text = ", ".join(f"{k}: {n}" for k, n in lengths.items())
        top.fail("[sweep]", f"combine = 'zip' needs equally long sweeps, got {text}")


def _analysis(table: TableReader) -> tuple[str, dict]:
    from rvops.replay.config import AnalysisConfig, read_keys

    model = table.string("model", "simplified", ANALYSIS_MODELS)
    values = read_keys(table, [k for k in AnalysisConfig.__dataclass_fields__ if k != "run"])
    table.finish()
    return model, values


def _fault_validation(top: TableReader, mode: str) -> FaultValidation | None:
    if mode != "fault_validation":
        if top.has("fault_validation"):
            top.fail("[fault_validation]", "only with trade.mode = 'fault_validation'")
        return None
    r = top.child("fault_validation", {})
    offset = r.integer(
        "draw_seed_offset", FaultValidation.draw_seed_offset, min_value=0, max_value=MAX_SEED
    )
    delay = r.number("fault_delay_s", FaultValidation.fault_delay_s, positive=True)
    r.finish()
    return FaultValidation(draw_seed_offset=offset, fault_delay_s=delay)


def build_scenario(spec: TradeSpec, point: dict[str, Any]) -> Scenario:
    """The base scenario with the fixed overrides and then the point's values applied."""
    return scenario_from_dict(
        spec.base_document, source=Path(spec.base_path).name, overrides={**spec.fixed, **point}
    )


def _check_first_point(spec: TradeSpec, top: TableReader) -> None:
    """Validate the base scenario with the fixed overrides and every swept value once, so a
    typo in a dotted key fails before any cluster starts (not as N failed rows)."""
    for param in spec.parameters:
        for value in param.values:
            try:
                build_scenario(spec, {param.key: value})
            except ConfigError as exc:
                top.fail(f"[sweep] {json.dumps(param.key)} = {show(value)}", str(exc))
    try:
        build_scenario(spec, {})
    except ConfigError as exc:
        top.fail("[trade] base", str(exc))
