"""Benchmark: the per-epoch assessment of rvops against a competent numpy baseline, same work
on the same epochs, in the same run.

rvops = ``assess_epochs`` (CW prediction on a 1,000-point grid, three indicators, accurate
``pc_sphere`` at the indicator instants and their neighbours, Eberly's ellipsoid distance;
"default" adds the rigorous whole-grid check), per epoch amortised over a batch.
Baseline = ``benchmarks.baseline`` (numpy/scipy, independent of rvops): ``assess_instants``
for the indicator-instants rows, ``assess_grid`` (every point a simple bound cannot exclude)
for the whole-grid rows; the numpy floor is one einsum of the covariances to the grid.
Two epoch mixes: the risky mix (converged V-bar holds alternating with radial hops onto the
target, Goggin's Mars case, R = 2 m: half the epochs on a collision course) and the sample
mix (the shipped sample pass's filter estimates, every ``SAMPLE_STRIDE``-th epoch).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks import BenchRow, baseline, measure, progress, verdict
from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import radial_hop_dv
from rvops.safety.assess import AssessmentConfig, assess_epochs

RADIUS_M = 2.0
RISKY_TARGET_S = 1e-3  # risky epoch with the whole-grid check
INSTANTS_TARGET_S = {1: 0.3e-3, 8: 1e-3}  # indicator instants only, 1 and 8 revolutions
RISKY_RATIO, SAMPLE_RATIO = 5.0, 20.0  # rvops default vs the baseline doing the same work
SAMPLE_STRIDE = {False: 40, True: 400}  # every n-th sample-pass epoch (quick: fewer)
SAMPLE_SCENARIO = (
    Path(__file__).resolve().parents[1] / "pipelines/scenarios/msr_four_hops_straight_line.toml"
)


def benchmark_epochs(n_epochs: int, seed: int = 1):
    """States (N, 6), covariances (N, 6, 6): alternating V-bar holds and radial hops."""
    chief = ChiefOrbit.circular(MARS, 480e3)
    n = chief.mean_motion_rad_s
    rng = np.random.default_rng(seed)
    y0 = rng.uniform(10.0, 50.0, n_epochs)
    x = np.zeros((n_epochs, 6))
    x[:, 1] = y0
    hop = np.arange(n_epochs) % 2 == 1
    x[hop, 3] = radial_hop_dv(-y0[hop], n)
    P = np.zeros((n_epochs, 6, 6))
    P[:, :3, :3] = np.eye(3) * 0.1**2
    P[:, 3:, 3:] = np.eye(3) * 1e-4**2
    return chief, np.arange(n_epochs) * 10.0, x, P


def sample_pass_estimates(seed: int = 1):
    """(chief, t_s, x, P) of the shipped sample pass' filter estimates (simulated in memory:
    the scenario and seed of recordings/sample_pass.mcap), i.e. a real pass' epoch mix."""
    from rvops.replay.options import AnalysisOptions
    from rvops.replay.read import read_records
    from rvops.replay.stages import estimate
    from rvops.sim.scenario import load_scenario
    from rvops.sim.simulate import simulate

    sim = simulate(load_scenario(SAMPLE_SCENARIO), seed=seed)
    options = AnalysisOptions()
    est = estimate(read_records(sim.metadata, sim.records, options), options)
    return sim.metadata.chief_orbit(), est.t_s, est.x, est.P


def _row(name, timing, repeat, per, target_s=None, note=""):
    cpu, wall = timing.cpu_s / per, timing.wall_s / per
    return BenchRow(
        "assessment", name, cpu, wall, repeat,
        target="" if target_s is None else f"<= {target_s * 1e3:g} ms CPU",
        verdict="" if target_s is None else verdict(cpu, target_s), note=note,
    )  # fmt: skip


def _ratio(name, slow, fast, target=None, note=""):
    value = slow.cpu_s / fast.cpu_s
    return BenchRow(
        "assessment", name, None, None, 0, target="" if target is None else f">= {target:g}x",
        verdict="" if target is None else verdict(value, target, at_least=True), note=note,
        value=value, unit="x",
    )  # fmt: skip


# rvops' side also integrates Posch's box Pc where the target lies inside the error ellipsoid
# (rvops.safety.assess); the baseline does not, so the ratios are a little low for rvops.
BOX_NOTE = "rvops also computes the box Pc of the epochs that hit the ellipsoid"


def _configs(revs: float) -> tuple[AssessmentConfig, AssessmentConfig]:
    """The default assessment (whole-grid check) and the indicator instants only."""
    cfg = AssessmentConfig(horizon_revs=revs, grid_points=1000, hardbody_radius_m=RADIUS_M)
    return cfg, replace(cfg, grid_check=False)


def _rvops_rows(label, chief, t, x, P, repeat, revs, targets) -> tuple[list[BenchRow], tuple]:
    """rvops' rows (default and instants only, per epoch) and their timings."""
    cfg, instants = _configs(revs)
    progress(f"assessment {label}: rvops")
    a = assess_epochs(t, x, P, chief, cfg)
    rv = measure(lambda: assess_epochs(t, x, P, chief, cfg), repeat)
    rv_i = measure(lambda: assess_epochs(t, x, P, chief, instants), repeat)
    B = t.size
    where = f"{B} epochs ({np.mean(a.pc_max > 1e-12):.0%} with Pc > 1e-12), {revs:g} rev, per epoch"
    rows = [
        _row(f"{label}: rvops default (whole-grid check)", rv, repeat, B, targets.get("default"),
             f"{where}; {a.pc_evaluations.mean():.0f} pc_sphere calls/epoch"),
        _row(f"{label}: rvops indicator instants only", rv_i, repeat, B, targets.get("instants"), where),
    ]  # fmt: skip
    return rows, (rv, rv_i)


def compare(
    label: str, chief, t, x, P, repeat: int, revs: float = 1.0, targets: dict | None = None,
    baseline_epochs: int | None = None,
):  # fmt: skip
    """rvops (default and instants only) vs the baseline (grid and instants) and the numpy
    floor on the same epochs, per epoch; ``targets``: {"default": s, "instants": s,
    "ratio": x} where the rows have one. ``baseline_epochs`` (--quick): the baseline, the
    floor and the ratios on the first that many epochs only, with rvops timed again on them
    for the ratios, while rvops' own rows keep every epoch (a call's fixed cost spread over a
    few epochs is not what a pass's batches cost)."""
    targets = targets or {}
    rows, (rv, rv_i) = _rvops_rows(label, chief, t, x, P, repeat, revs, targets)
    if baseline_epochs is not None:
        few = slice(0, baseline_epochs)
        label = f"{label}, first {baseline_epochs} epochs"
        t, x, P = t[few], x[few], P[few]
        rv, rv_i = _rvops_rows(label, chief, t, x, P, repeat, revs, {})[1]
    B = t.size
    cfg = _configs(revs)[0]
    phi = baseline.hcw_stm(chief.mean_motion_rad_s, baseline.grid_times(chief.period_s, revs, 1000))
    progress(f"assessment {label}: baseline")
    grid_evals = baseline.assess_grid(x, P, phi, RADIUS_M, cfg.check_floor)[2] / B
    bl = measure(lambda: baseline.assess_grid(x, P, phi, RADIUS_M, cfg.check_floor), repeat)
    bl_i = measure(lambda: baseline.assess_instants(x, P, phi, RADIUS_M), repeat)
    floor = measure(lambda: baseline.covariance_floor(P, phi), repeat)
    return rows + [
        _row(f"{label}: baseline whole grid", bl, repeat, B, None,
             f"numpy 64x64 Gauss-Legendre Pc at the instants + {grid_evals:.0f} points/epoch a chi2 bound keeps"),
        _row(f"{label}: baseline indicator instants", bl_i, repeat, B, None, "numpy, the same instants"),
        _row(f"{label}: numpy floor", floor, repeat, B, None, "one einsum: Phi_r P Phi_r^T on the grid"),
        _ratio(f"{label}: baseline / rvops, default (same work)", bl, rv, targets.get("ratio"),
               f"CPU; whole-grid maximum on both sides; {BOX_NOTE}"),
        _ratio(f"{label}: baseline / rvops, instants only (same work)", bl_i, rv_i, None,
               BOX_NOTE),
        _ratio(f"{label}: rvops default / numpy floor", rv, floor, None, "how far above the floor"),
    ]  # fmt: skip


def run(quick: bool) -> list[BenchRow]:
    repeat = 5  # --quick: the baseline on fewer epochs, the same medians
    chief, t, x, P = benchmark_epochs(40)
    rows = compare(
        "risky mix", chief, t, x, P, repeat,
        targets={"default": RISKY_TARGET_S, "instants": INSTANTS_TARGET_S[1], "ratio": RISKY_RATIO},
        baseline_epochs=6 if quick else None,
    )  # fmt: skip
    if not quick:
        rows += compare(
            "risky mix 8 rev", chief, t, x, P, repeat, revs=8.0,
            targets={"instants": INSTANTS_TARGET_S[8]},
        )  # fmt: skip
    chief, t, x, P = sample_pass_estimates()
    k = SAMPLE_STRIDE[quick]
    rows += compare(
        f"sample mix (every {k}th epoch)", chief, t[::k], x[::k], P[::k], repeat,
        targets={"ratio": SAMPLE_RATIO},
    )  # fmt: skip
    return rows + _sample_risky_rows(chief, t, x, P, repeat)


def _sample_risky_rows(chief, t, x, P, repeat: int) -> list[BenchRow]:
    """The sample pass's risky epochs (Pc > 1e-12) with the whole-grid check, per epoch."""
    cfg = AssessmentConfig(horizon_revs=1.0, grid_points=1000, hardbody_radius_m=RADIUS_M)
    risky = assess_epochs(t, x, P, chief, cfg).pc_max > 1e-12
    tr, xr, Pr = t[risky], x[risky], P[risky]
    progress(f"assessment: the sample pass's {tr.size} risky epochs")
    timing = measure(lambda: assess_epochs(tr, xr, Pr, chief, cfg), repeat)
    evals = assess_epochs(tr, xr, Pr, chief, cfg).pc_evaluations.mean()
    return [
        _row(
            "sample pass risky epochs: rvops default", timing, repeat, tr.size, RISKY_TARGET_S,
            f"the {tr.size} epochs with Pc > 1e-12 of {t.size}; {evals:.0f} pc_sphere calls/epoch",
        )
    ]  # fmt: skip
