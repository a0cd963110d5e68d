"""Benchmarks of the deterministic horizon probability (Hall's 3D-Nc, rvops.safety.horizon_nc)
on NASA CARA's Alfano (2009) suite and per epoch of a pass.

Rows per Alfano case (tests/data/alfano_2009: CARA's CDM states in rvops's RIC frame,
CARA's 1e8-trial Monte Carlo and Pc3D_Hall values): the wall-time median of one case (window
TCA +- T, two-body model, a 17-point initial grid), with the ratio to CARA's Monte Carlo and
the CPU time in the note (the machine is shared: CPU is the steadier figure). Cases 1-4 and
9-10 also with HCW, which shows why eccentric chiefs get the two-body model. The baseline is
the same question answered the way the tests check it: a numpy Monte Carlo of entries on the
same two-body grid (``horizon.entries_monte_carlo``), at the sample count that brings its
standard error to 1 % on case 1. The last rows: the horizon Nc of every epoch of the shipped
sample pass (CW), per epoch.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from benchmarks import QUICK_REPEAT, BenchRow, Timing, measure
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.kepler import kepler_relative_stm
from rvops.safety.horizon import entries_monte_carlo
from rvops.safety.horizon_nc import expected_entries, shared_stm

SUITE = "horizon"
ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "tests/data/alfano_2009/cases.json"
SAMPLE = ROOT / "recordings/sample_pass.mcap"
GRID = 17
QUICK_STRIDE = 6
TARGET = "<= 50 ms a case; within 3 % of CARA's Monte Carlo (cases 1-8; 9-10 eccentric)"


def _case_rows(gm: float, case: dict, repeat: int) -> list[BenchRow]:
    x, P = np.array(case["rel_ric_tca"]), np.array(case["P_ric_tca"])
    T, R, k = case["final_time_s"], case["hbr_m"], case["case"]
    chief = np.array(case["x1_eci"])
    tau = np.linspace(-T, T, GRID)
    models = {"two-body": shared_stm(lambda t: kepler_relative_stm(gm, chief, t))}
    if k in (1, 2, 3, 4, 9, 10):
        n = case["orbit1"]["n_mean_rad_s"]
        models["HCW"] = shared_stm(lambda t: cw_stm(n, t))
    rows = []
    for name, stm in models.items():

        def one(stm=stm):
            return expected_entries(x, P, stm, tau, R)

        t = measure(one, repeat=repeat)
        res = one()
        ratio = res.nc[0] / case["ref"]["CARA_PcMC"]
        judged = name == "two-body" and k <= 8  # the target: cases 1-8 (9-10: eccentric)
        ok = t.cpu_s <= 0.05 and abs(ratio - 1.0) <= 0.03
        rows.append(
            BenchRow(
                suite=SUITE, name=f"Alfano {k:2d}: Nc, {name} model", cpu_s=t.cpu_s,
                wall_s=t.wall_s, repeats=repeat, target=TARGET if name == "two-body" else "",
                verdict=("PASS" if ok else "OVER") if judged else "",
                note=f"Nc {res.nc[0]:.5g} = {ratio:.4f} x CARA MC, "
                f"{res.nc[0] / case['ref']['CARA_Pc3D']:.4f} x CARA Pc3D; inside at start "
                f"{res.p_inside_start[0]:.3g}; {res.n_rate_evals} rate evaluations",
            )
        )  # fmt: skip
    return rows


def _baseline(gm: float, case: dict, quick: bool, repeat: int) -> BenchRow:
    x, P = np.array(case["rel_ric_tca"]), np.array(case["P_ric_tca"])
    T, R = case["final_time_s"], case["hbr_m"]
    phi = kepler_relative_stm(gm, np.array(case["x1_eci"]), np.linspace(-T, T, 2000))[:, :3]
    samples = 5_000 if quick else 40_000  # 40k: 1 % standard error at Pc = 0.22

    def mc_run():
        return entries_monte_carlo(x, P, phi, R, samples, 1)

    mc, timing = _one_run(mc_run)
    # --quick: that one run (seconds each: medians do not fit its budget)
    t = timing if quick else measure(mc_run, repeat)
    return BenchRow(
        suite=SUITE, name=f"Alfano {case['case']:2d}: baseline Monte Carlo of entries",
        cpu_s=t.cpu_s, wall_s=t.wall_s, repeats=1 if quick else repeat,
        note=f"{samples} samples x 2000-point two-body grid: mean entries "
        f"{mc.mean_entries[0]:.4g} +- {mc.mean_entries_se[0]:.2g}",
    )  # fmt: skip


def _one_run(fn):
    """(fn(), its Timing) of one unwarmed call."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, Timing(time.process_time() - c0, time.perf_counter() - t0)


def _pass_rows(quick: bool, repeat: int) -> list[BenchRow]:
    from rvops.replay.analyze import analyze_run
    from rvops.replay.config import AnalysisConfig
    from rvops.replay.options import AnalysisOptions
    from rvops.replay.read import read_file
    from rvops.safety.horizon_pass import horizon_over_epochs

    options = AnalysisOptions(config=AnalysisConfig(horizon_nc=False))
    result = analyze_run(SAMPLE, options)
    chief = read_file(SAMPLE, options).metadata.chief_orbit()
    e = result.epochs
    every = QUICK_STRIDE if quick else 1  # --quick: a sixth of the epochs, the same mix
    t_s, x, P = e.t_s[::every], e.x[::every], e.P[::every]
    n = t_s.size

    def run():
        return horizon_over_epochs(t_s, x, P, chief, 1.0, result.hardbody_radius_m)

    out = run()
    t = measure(run, repeat)
    which = "every epoch" if every == 1 else f"every {every}th epoch"
    return [
        BenchRow(
            suite=SUITE, name="sample pass: horizon Nc per epoch (HCW, 1 rev)",
            cpu_s=t.cpu_s / n, wall_s=t.wall_s / n, repeats=repeat,
            note=f"{which} ({n}) in {t.wall_s:.2f} s wall, {t.cpu_s:.2f} s CPU (the captured "
            f"tail too); {out.n_rate_evals / n:.0f} rate evaluations per epoch; peak Nc "
            f"{out.nc.max():.3g}",
        )
    ]  # fmt: skip


def run(quick: bool = False) -> list[BenchRow]:
    data = json.loads(CASES.read_text())
    gm, cases = data["gm"], data["cases"]
    repeat = QUICK_REPEAT if quick else 7
    rows = [r for case in cases for r in _case_rows(gm, case, repeat)]
    rows.append(_baseline(gm, cases[0], quick, 3))
    rows += _pass_rows(quick, QUICK_REPEAT)
    return rows
