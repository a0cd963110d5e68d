"""Fig. 5/6-like picture of a plan (Breger & How): nominal trajectory, abort trajectories and
the target region, in the in-track / radial plane and the in-track / cross-track plane."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Rectangle

from rvops.atomic import atomic_path
from rvops.guidance.safe_lp import PlanResult
from rvops.guidance.safe_metrics import PASSIVE, abort_positions, nominal_positions

PLANES = ((1, 0, "in-track y (m)", "radial x (m)"), (1, 2, "in-track y (m)", "cross-track z (m)"))


def plot_plan(result: PlanResult, path) -> None:
    """Write a PNG: nominal (dots at the steps) and, per failure step in F, the abort (x)."""
    p = result.problem
    s = result.signed_mmps
    nominal, _ = nominal_positions(p, s, p.check_substeps)
    seqs = result.sequences or [PASSIVE]
    fig, axes = plt.subplots(len(seqs), 2, figsize=(11, 4.2 * len(seqs)), squeeze=False)
    for row, seq in enumerate(seqs):
        aborts, _ = abort_positions(p, result.mode_spec, seq, s, list(p.failure_steps))
        hits = p.target.contains(aborts).any(axis=1)
        for ax, (i, j, xl, yl) in zip(axes[row], PLANES):
            for traj, hit in zip(aborts, hits):
                ax.plot(traj[:, i], traj[:, j], color="tab:red" if hit else "tab:orange", lw=0.7)
                ax.plot(
                    traj[:: p.check_substeps, i],
                    traj[:: p.check_substeps, j],
                    "x",
                    ms=3,
                    color="tab:red" if hit else "tab:orange",
                )
            ax.plot(nominal[:, i], nominal[:, j], color="tab:blue", lw=1.5)
            ax.plot(
                nominal[:: p.check_substeps, i],
                nominal[:: p.check_substeps, j],
                "o",
                ms=4,
                color="tab:blue",
            )
            c, h = p.target.center_m, p.target.half_extents_m
            ax.add_patch(
                Rectangle((c[i] - h[i], c[j] - h[j]), 2 * h[i], 2 * h[j], color="k", alpha=0.4)
            )
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
        n_hit = int(hits.sum())
        axes[row][0].set_title(
            f"{result.mode} [{seq.name}]: {result.nominal_cost_mmps:.2f} mm/s, "
            f"{n_hit} of {len(hits)} aborts hit the target",
            loc="left",
            fontsize=10,
        )
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
