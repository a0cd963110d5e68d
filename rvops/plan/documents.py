"""A solved plan as documents: PLAN.json and a `rvops simulate` scenario (plain dicts; the
command writes them, the scenario through ``rvops.config.toml_file.to_toml``). The scenario follows docs/scenario-format.md: model "cw", the plan's
initial state as an explicit RIC chaser state, and the nominal inputs as `[[maneuver]]`
impulses (a ZOH burn of one step is flown as ``zoh_subimpulses`` equal impulses at the
midpoints of equal sub-intervals, which converges to the burn as their number grows).
"""

from __future__ import annotations

import numpy as np

from rvops.guidance.safe_lp import PlanResult
from rvops.guidance.safe_metrics import nominal_states
from rvops.guidance.safe_modes import LONG_HORIZON_REVS, MAX_DRIFT_REVS
from rvops.plan.plan_file import ScenarioExport

PLAN_SCHEMA = "rvops.plan/1"


def _round(x, digits: int = 12):
    return np.round(np.asarray(x, float), digits).tolist()


def plan_document(r: PlanResult) -> dict:
    """PLAN.json: manoeuvres (t, dv RIC), safe sequences, costs (mm/s), P_col, solver report."""
    p = r.problem
    dt = p.dt_s
    sequences = {
        name: {
            "dv_ric_mps": _round(dv),
            "t_after_failure_s": [j * dt for j in range(len(dv))],
            "cost_mmps": r.safety_cost_mmps[name],
        }
        for name, dv in r.safe_dv_mps.items()
    }
    return {
        "schema": PLAN_SCHEMA,
        "plan": p.name,
        "mode": r.mode,
        "label": r.label,
        "frame": "RIC",
        "units": {"t": "s", "dv": "m/s", "cost": "mm/s", "state": "m, m/s"},
        "thrust_model": p.thrust_model,
        "mean_motion_rad_s": p.n_rad_s,
        "dt_s": dt,
        "steps": p.steps,
        "mass_kg": p.mass_kg,
        "initial_state_ric": _round(p.x0),
        "maneuvers": _maneuvers(r),
        "nominal_states_ric": _round(nominal_states(p, r.signed_mmps)),
        "safe_sequences": sequences,
        "fuel_cost_mmps": {
            "nominal": r.nominal_cost_mmps,
            "safety": r.safety_cost_mmps,
            "safety_total": float(sum(r.safety_cost_mmps.values())),
        },
        "failure_steps": list(p.failure_steps),
        "failure_probability": p.failure_probability,
        "p_col": r.p_col,
        "p_col_by_sequence": r.p_col_by_sequence,
        "p_col_overbound": r.p_col_overbound,
        "colliding_failure_steps": r.colliding_failure_steps,
        "p_col_long": r.p_col_long,
        "p_col_long_by_sequence": r.p_col_long_by_sequence,
        "colliding_failure_steps_long": r.colliding_failure_steps_long,
        "long_horizon": {
            "min_orbits": LONG_HORIZON_REVS,
            "max_orbits": MAX_DRIFT_REVS,
            "until": "the abort's drift has left the target's along-track reach",
            "unresolved_failure_steps": r.long_horizon_unresolved_steps,
        },
        "solver": _solver_report(r),
    }


def _maneuvers(r: PlanResult) -> list[dict]:
    """The nominal burns (steps with a non-zero delta-v)."""
    p, dt = r.problem, r.problem.dt_s
    zoh = p.thrust_model == "zoh"
    return [
        {
            "step": k,
            "t_s": k * dt,
            "duration_s": dt if zoh else 0.0,
            "dv_ric_mps": _round(r.dv_mps[k]),
            "accel_ric_mps2": _round(r.dv_mps[k] / dt) if zoh else None,
        }
        for k in range(p.steps)
        if np.any(np.abs(r.dv_mps[k]) > 1e-12)
    ]


def _solver_report(r: PlanResult) -> dict:
    p = r.problem
    return {
        "name": "HiGHS (scipy.optimize.milp)",
        "status": r.status,
        "strategy": r.strategy,
        "mip_gap": None if np.isnan(r.mip_gap) else r.mip_gap,
        "solve_time_s": r.solve_time_s,
        "iterations": r.iterations,
        "binaries": r.n_binaries,
        "time_limit_s": p.time_limit_s,
        "mip_rel_gap": p.mip_rel_gap,
        "iteration_time_limit_s": p.iteration_time_limit_s,
    }


def scenario_impulses(r: PlanResult, subimpulses: int) -> list[tuple[float, np.ndarray]]:
    """(t_s, dv_ric_mps) impulses that fly the nominal plan."""
    p = r.problem
    out = []
    for k in range(p.steps):
        dv = r.dv_mps[k]
        if not np.any(np.abs(dv) > 1e-12):
            continue
        if p.thrust_model == "impulsive":
            out.append((k * p.dt_s, dv))
            continue
        for m in range(subimpulses):
            out.append(((k + (m + 0.5) / subimpulses) * p.dt_s, dv / subimpulses))
    return out


def scenario_document(r: PlanResult, export: ScenarioExport | None = None) -> dict:
    """A scenario (docs/scenario-format.md) that `rvops simulate` flies: the plan open loop.

    After a fault `rvops simulate` stops all manoeuvres, i.e. the abort is passive drift; the
    active modes' safe sequences are not flown (they appear in PLAN.json only).
    """
    p, ex = r.problem, export or ScenarioExport()
    rate, sub = ex.sensor_rate_hz, ex.zoh_subimpulses
    # f is per plan step (eq. 21); spread it over the observations of a step
    p_obs = p.failure_probability / max(rate * p.dt_s, 1.0)
    duration = (p.steps + p.horizon_steps) * p.dt_s
    return {
        "run": {
            "name": f"{p.name}_{r.mode}",
            "description": f"rvops plan {p.name}, mode {r.mode} ({r.label})",
            "seed": ex.seed,
            "model": "cw",
            "end": "duration",
            "duration_s": duration,
        },
        "chief": {"body": "earth", "mean_motion_rad_s": p.n_rad_s},
        "chaser": {
            "type": "ric",
            "position_m": _round(p.x0[:3]),
            "velocity_mps": _round(p.x0[3:]),
        },
        "sensor": {"rate_hz": rate, "sigma_m": ex.sensor_sigma_m},
        "safety": {
            "hardbody_radius_m": float(np.max(p.target.half_extents_m))
            if ex.hardbody_radius_m is None
            else ex.hardbody_radius_m,
            "box_half_extents_m": _round(p.target.half_extents_m),
            "p_fault_per_observation": p_obs,
            "p_fault_per_maneuver": p_obs,
        },
        "maneuver": [
            {"t_s": float(t), "dv_ric_mps": _round(dv)} for t, dv in scenario_impulses(r, sub)
        ],
    }
