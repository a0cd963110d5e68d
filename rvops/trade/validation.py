"""Fault Monte Carlo validation of the predicted collision probability (docs/trade.md).

Each fault-validation task (``task.fault_metrics``) drew a fault epoch j from the fault model
conditioned on a fault in Goggin's window, flew the pass with a loss of manoeuvring just after
observation j and recorded whether the free-drifting truth entered the hard-body sphere
within the prediction horizon, next to the predicted Pc_j (the instantaneous maximum over the
horizon). Over many runs:

    empirical  r = (#collided) / N                 (Clopper-Pearson 95 % interval)
    predicted  p = mean_j Pc_j                     (same draws; its own MC standard error)

both estimate the CONDITIONAL quantity P(collision | a fault in the window); the total
probability is P(fault in window) times it (Breger eq. 20-21: P_col = sum_j f_j Pc_j =
(sum_j f_j) E_w[Pc_j], w_j = f_j / sum f). Validating the conditional rate is what makes the
Monte Carlo feasible: unconditional faults are rare (P_F ~ 1e-4 per observation), so an
unconditional run count would need ~1e4 runs per collision.

The plain conditional rate is unbiased only when every seed has the same window; the report
also compares the unconditional totals, each run weighted by its P(fault in window)
(``weighted_totals``), with a paired normal interval.

Binned by predicted Pc level, the same comparison shows where the instantaneous maximum
understates the true rate (the truth can enter the sphere at any instant of the horizon, so
P(collision) >= max_t P(inside at t) for a consistent Gaussian estimate) or overstates it
(an inconsistent, too-wide covariance or prediction-model error).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl
from scipy.stats import beta

from rvops.trade.spec import TradeSpec
from rvops.trade.task import STATUS_OK

CONFIDENCE = 0.95
Z95 = 1.959964  # two-sided 95 % normal quantile, for the paired difference of the totals
PC_BIN_EDGES = (0.0, 1e-3, 0.1, 0.5, 0.9, 0.99, 1.0 + 1e-12)  # predicted-Pc bins for the report


def clopper_pearson(k: np.ndarray | int, n: np.ndarray | int, confidence: float = CONFIDENCE):
    """Exact binomial confidence interval (lo, hi) for k successes in n trials: the beta
    quantiles B(a/2; k, n-k+1) and B(1-a/2; k+1, n-k) (Clopper & Pearson 1934)."""
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    a = 1.0 - confidence
    with np.errstate(invalid="ignore"):
        lo = np.where(k > 0, beta.ppf(a / 2, k, n - k + 1), 0.0)
        hi = np.where(k < n, beta.ppf(1 - a / 2, k + 1, n - k), 1.0)
    return lo, hi


@dataclass(frozen=True)
class Comparison:
    runs: int
    collisions: int
    empirical_rate: float
    ci_low: float
    ci_high: float
    predicted_mean: float
    predicted_stderr: float

    @property
    def inside(self) -> bool:
        return self.ci_low <= self.predicted_mean <= self.ci_high

    @property
    def verdict(self) -> str:
        if self.inside:
            return "consistent"
        return "understates" if self.predicted_mean < self.ci_low else "overstates"


def compare(collided: np.ndarray, predicted: np.ndarray) -> Comparison:
    """Empirical collision rate (with its CP interval) against the mean predicted Pc."""
    collided = np.asarray(collided, dtype=bool)
    predicted = np.asarray(predicted, dtype=float)
    n, k = collided.size, int(collided.sum())
    lo, hi = clopper_pearson(k, n)
    stderr = float(predicted.std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return Comparison(
        n, k, k / n if n else float("nan"), float(lo), float(hi), float(predicted.mean()), stderr
    )


def validation_table(tasks: pl.DataFrame, point_keys: tuple[str, ...] = ()) -> pl.DataFrame:
    """Per point (and overall per point, bin = "all"): the comparison in predicted-Pc bins."""
    ok = tasks.filter(pl.col("status") == STATUS_OK)
    rows = []
    groups = ok.partition_by(list(point_keys), as_dict=True) if point_keys else {(): ok}
    for key, group in groups.items():
        point = dict(zip(point_keys, key if isinstance(key, tuple) else (key,)))
        pc = group["pc_at_fault"].to_numpy()
        hit = group["collided"].to_numpy() > 0.5
        p_window = group["p_fault_in_window"].to_numpy()
        rows.append(point | _row("all", hit, pc, p_window))
        edges = np.asarray(PC_BIN_EDGES)
        which = np.clip(np.searchsorted(edges, pc, side="right") - 1, 0, edges.size - 2)
        for b in range(edges.size - 1):
            sel = which == b
            if sel.any():
                label = f"[{edges[b]:g}, {min(edges[b + 1], 1.0):g}]"
                rows.append(point | _row(label, hit[sel], pc[sel], p_window[sel]))
    return pl.DataFrame(rows)


def weighted_totals(
    hit: np.ndarray, pc: np.ndarray, p_window: np.ndarray
) -> tuple[float, float, float]:
    """(empirical, predicted, stderr of their paired difference) of the UNCONDITIONAL total.

    Run r drew j from w = f / P_r(fault in window), so E[P_r(window) x Pc_j] = sum_j f_j Pc_j =
    P_T of that seed (Breger eq. 20) and E[P_r(window) x collided] = its true collision
    probability: weighting by P(fault in window) removes the bias of the plain conditional
    rate when windows differ between seeds (a pass that misses the OS has a longer window).
    Both means use the same draws, so the difference has a paired standard error.
    """
    e = p_window * hit
    q = p_window * pc
    n = e.size
    stderr = float((e - q).std(ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return float(e.mean()), float(q.mean()), stderr


def _row(label: str, hit: np.ndarray, pc: np.ndarray, p_window: np.ndarray) -> dict:
    """One comparison; the unconditional totals only for the "all" row (a bin is a subset
    selected by the prediction, so its weighted mean is no total)."""
    c = compare(hit, pc)
    empirical, predicted, stderr = weighted_totals(hit.astype(float), pc, p_window)
    z = (
        abs(empirical - predicted) / stderr
        if stderr > 0
        else (0.0 if empirical == predicted else float("inf"))
    )
    verdict = (
        "consistent" if z <= Z95 else ("understates" if predicted < empirical else "overstates")
    )
    if label != "all":
        empirical = predicted = stderr = float("nan")
        verdict = None
    return {
        "pc_bin": label,
        "runs": c.runs,
        "collisions": c.collisions,
        "empirical_rate": c.empirical_rate,
        "ci95_low": c.ci_low,
        "ci95_high": c.ci_high,
        "predicted_mean_pc": c.predicted_mean,
        "predicted_stderr": c.predicted_stderr,
        "verdict": c.verdict,
        "p_fault_in_window": float(p_window.mean()),
        # Unconditional totals, mean over seeds (see weighted_totals).
        "empirical_total": empirical,
        "predicted_total": predicted,
        "total_diff_stderr": stderr,
        "total_verdict": verdict,
    }


def validation_path(tasks_path: Path) -> Path:
    """OUT.validation.parquet for OUT.parquet."""
    return tasks_path.with_name(tasks_path.name.removesuffix(".parquet") + ".validation.parquet")


def write_validation(spec: TradeSpec, tasks: pl.DataFrame, tasks_path: Path):
    """OUT.validation.parquet beside OUT.parquet; returns (path, table)."""
    from rvops.atomic import atomic_path

    table = validation_table(tasks, spec.parameter_keys)
    path = validation_path(tasks_path)
    buffer = io.BytesIO()  # encoded in memory, written by Python: a full disk is an OSError
    table.write_parquet(buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())
    return path, table


def validation_report(table: pl.DataFrame) -> str:
    """A few lines for stderr: one per point and bin."""
    lines = ["fault Monte Carlo: empirical collision rate given a fault vs mean predicted Pc"]
    fixed = set(_row("all", np.zeros(1, bool), np.zeros(1), np.zeros(1)))
    for r in table.iter_rows(named=True):
        point = ", ".join(f"{k} = {v}" for k, v in r.items() if k not in fixed)
        if r["pc_bin"] == "all":
            lines.append(f" {point or 'all runs'}:")
        lines.append(
            f"  {r['pc_bin']:>14}: {r['collisions']}/{r['runs']} = {r['empirical_rate']:.3f} "
            f"[{r['ci95_low']:.3f}, {r['ci95_high']:.3f}] vs predicted "
            f"{r['predicted_mean_pc']:.3f} +- {r['predicted_stderr']:.3f} -> {r['verdict']}"
        )
        if r["pc_bin"] == "all":
            lines.append(
                f"  {'total':>14}: {r['empirical_total']:.4g} vs predicted {r['predicted_total']:.4g}"
                f" (paired stderr {r['total_diff_stderr']:.2g}) -> {r['total_verdict']}"
            )
    return "\n".join(lines)
