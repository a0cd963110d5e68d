"""One trade task = one (point, seed): simulate and analyse in memory, return one row.

A task never raises: any exception becomes a row with ``status = "failed"`` and the error
text, so one bad point cannot stop a sweep of thousands. Rows are plain dicts of scalars
(column meanings in docs/trade.md); ``run_batch`` runs several tasks in one Dask task so the
scheduler overhead is paid once per batch.
"""

from __future__ import annotations

import copy
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from rvops.errors import ConfigError
from rvops.safety.risk import first_fault_probabilities
from rvops.sim.scenario import Scenario, scenario_from_dict
from rvops.trade.spec import (
    FORMULA_METRICS,
    SIM_METRICS,
    TradeSpec,
    build_scenario,
    point_id,
    task_id,
)

STATUS_OK = "ok"
STATUS_FAILED = "failed"
ERROR_TEXT_CHARS = 2000  # keep the error column readable; the last frames matter most
FAULT_METRICS = (
    "fault_epoch_index",
    "fault_time_s",
    "fault_at_maneuver",
    "pc_at_fault",
    "p_fault_in_window",
    "collided",
    "collision_time_s",
    "min_true_range_after_fault_m",
)


@dataclass(frozen=True)
class TradeTask:
    """One (point, seed) of a trade: the unit of work whose result is one row."""

    task_id: str
    point_id: str
    point_index: int
    seed: int
    point: dict[str, Any]


def make_tasks(spec: TradeSpec) -> list[TradeTask]:
    """Every task of the trade, point-major (all seeds of point 0, then point 1, ...)."""
    return [
        TradeTask(task_id(p, s), point_id(p), i, int(s), p)
        for i, p in enumerate(spec.points())
        for s in spec.seeds
    ]


def metric_names(spec: TradeSpec) -> tuple[str, ...]:
    return FAULT_METRICS if spec.mode == "fault_validation" else spec.metrics


# ------------------------------------------------------------------------ sweep rows


def sweep_metrics(spec: TradeSpec, scenario: Scenario, seed: int) -> dict[str, Any]:
    from rvops.replay.tables import summary
    from rvops.trade.inmemory import analysis_options, simulate_and_analyze

    sim, result = simulate_and_analyze(
        scenario, seed, analysis_options(spec.analysis_model, spec.analysis)
    )
    pass_summary = summary(result)
    formulas = pass_summary.get("total_collision_probability_formulas") or {}
    sim_values = {
        "sim_capture_time_s": sim.capture_time_s,
        "sim_fault_time_s": sim.fault_time_s,
        "sim_burns": sum(1 for m in sim.maneuvers if m.executed),
        "sim_collided": any(e.kind == "collision" for e in sim.events),
    }
    out = {}
    for m in spec.metrics:
        if m in SIM_METRICS:
            out[m] = sim_values[m]
        elif m in FORMULA_METRICS:
            out[m] = formulas.get(m)
        else:
            out[m] = pass_summary.get(m)
    return out


# ------------------------------------------------------------------------ fault Monte Carlo


def faulted_scenario(scenario: Scenario, fault_t_s: float, horizon_s: float) -> Scenario:
    """The same pass with a loss of manoeuvring at ``fault_t_s`` and the truth drifting
    freely until ``fault_t_s + horizon_s`` (end = "duration": the collision is logged)."""
    doc = copy.deepcopy(scenario.document)
    run = doc.setdefault("run", {})
    run.pop("duration_revs", None)
    run["duration_s"] = float(fault_t_s + horizon_s)
    run["end"] = "duration"
    doc["fault"] = {"t_s": float(fault_t_s)}
    return scenario_from_dict(doc, source=f"{scenario.source} (fault at {fault_t_s:.3f} s)")


def fault_metrics(spec: TradeSpec, scenario: Scenario, seed: int) -> dict[str, Any]:
    """One fault Monte Carlo run (docs/trade.md, "Fault Monte Carlo validation").

    1. simulate the nominal pass and filter it as the analysis does: Goggin's counting
       window and the fault probability P_F_j of every epoch;
    2. draw the fault epoch j from the fault model CONDITIONED on a fault in the window,
       w_j = P_F_j prod_{i<j}(1 - P_F_i) / sum(...), and predict Pc_j there (the analysis'
       instantaneous maximum over the horizon, ``fault_predict``);
    3. re-fly the same seed (same noise and execution errors up to j) with a loss of
       manoeuvring just after observation j and free drift for the horizon; record whether
       the truth enters the hard-body sphere.
    E[collided] is then compared with E_w[Pc_j] (``validation``).
    """
    from rvops.sim.simulate import simulate
    from rvops.trade.fault_predict import pass_estimates, predicted_pc
    from rvops.trade.inmemory import analysis_options

    if scenario.fault is not None:
        raise ConfigError(
            f"{scenario.source}: fault validation needs a base scenario without [fault]"
        )
    fault_options = spec.fault_validation
    options = analysis_options(spec.analysis_model, spec.analysis)
    sim = simulate(scenario, seed=seed)
    estimates = pass_estimates(sim, options)
    weights = first_fault_probabilities(estimates.p_fault, estimates.in_risk_window)
    p_window = float(weights.sum())
    if not p_window > 0.0:
        raise ConfigError(
            f"{scenario.source}: no epoch in the risk window has a fault probability > 0"
        )
    rng = np.random.default_rng([seed, fault_options.draw_seed_offset])
    j = int(rng.choice(weights.size, p=weights / p_window))
    pc_j = float(predicted_pc(sim, estimates, [j], options)[0])
    fault_t = float(estimates.t_s[j]) + fault_options.fault_delay_s
    horizon_s = options.config.horizon_revs * scenario.period_s
    faulted = simulate_faulted(scenario, seed, fault_t, horizon_s)
    capture_t_s = faulted.capture_time_s
    collided = capture_t_s is not None and capture_t_s >= fault_t - fault_options.fault_delay_s
    return {
        "fault_epoch_index": j,
        "fault_time_s": fault_t,
        "fault_at_maneuver": bool(estimates.maneuver[j]),
        "pc_at_fault": pc_j,
        "p_fault_in_window": p_window,
        "collided": bool(collided),
        "collision_time_s": capture_t_s if collided else None,
        "min_true_range_after_fault_m": _min_range_after(faulted, fault_t),
    }


def simulate_faulted(scenario: Scenario, seed: int, fault_t_s: float, horizon_s: float):
    from rvops.sim.simulate import simulate

    return simulate(faulted_scenario(scenario, fault_t_s, horizon_s), seed=seed)


def _min_range_after(sim, t0_s: float) -> float | None:
    ranges = [float(np.linalg.norm(np.asarray(r.state)[:3])) for r in sim.truth if r.t_s >= t0_s]
    return min(ranges) if ranges else None


# ------------------------------------------------------------------------ running


def run_task(spec: TradeSpec, task: TradeTask) -> dict[str, Any]:
    """The row of one task; failures are rows too (status, error text)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "task_id": task.task_id,
        "point_id": task.point_id,
        "point_index": task.point_index,
        "seed": task.seed,
    }
    try:
        scenario = build_scenario(spec, task.point)
        compute = fault_metrics if spec.mode == "fault_validation" else sweep_metrics
        values = compute(spec, scenario, task.seed)
        row |= {"status": STATUS_OK, "error": None}
    except Exception as exc:
        values = dict.fromkeys(metric_names(spec))
        text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        tail = "".join(traceback.format_tb(exc.__traceback__)[-3:])
        row |= {"status": STATUS_FAILED, "error": f"{text}\n{tail}"[-ERROR_TEXT_CHARS:]}
    row["elapsed_s"] = time.perf_counter() - t0
    return row | values


def run_batch(spec: TradeSpec, tasks: list[TradeTask]) -> list[dict[str, Any]]:
    """Rows of several tasks, run one after another in this process (one Dask task)."""
    return [run_task(spec, t) for t in tasks]
