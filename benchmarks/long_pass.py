"""``rvops bench --only long_pass``: a day of 1 Hz navigation, generated on the fly and analysed.

The pass (86,400 epochs: a +50 m V-bar hold, then the radial hop onto the target, 0.1 m fixes
every second, ``analyze.write_long_pass``) is written to a temporary MCAP, never committed,
and ``rvops analyze`` runs on it in a fresh subprocess: CPU seconds (``resource.getrusage``)
and peak RSS of that process. Targets: <= 15 CPU-s and <= 450 MB for the 86,400-epoch pass;
peak RSS independent of the pass length (100,000 epochs minus 1,000 epochs <= 50 MB).
``--quick`` skips it (one "full run only" row). The capture comes at ~41 % of the day; after
it the horizon Nc and the model comparison are not computed (docs/safety.md, "After the
capture"), so most of the pass's CPU is the approach's horizon Nc and the assessment, reading,
filtering and writing of every epoch.

The growth row compares two passes with the same regimes at the same times
(``write_transfer_pass``): a +50 m V-bar hold, at 300 s a transfer burn onto the target, the
risky approach and the capture at 900 s, all inside the first 1,000 epochs; the longer pass
goes on drifting freely away from the target (safe, ~25 km after 100,000 s). A hold-then-hop
pass would not do: its 1,000-epoch cut ends before the approach, so the difference would
include the working set of the risky epochs (kernels loaded, the whole-grid check's arrays),
which a short pass never reaches, instead of what the length costs. The drift has few state
changes: memory held per event is not what this row measures. The verdict is the growth as
``rvops analyze`` runs. It imports the output writers' libraries (Rerun, pyarrow) after its
first batch, so a one-batch pass loads them into that batch's freed working set while a
longer pass runs its later batches on top of them: a fixed cost (~50 MB measured) that every
pass of two or more batches pays. A second row, without a target, shows the growth against
the short pass with those libraries imported before its batch: the part that grows with the
length.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from benchmarks import BenchRow, full_run_only, progress, verdict
from benchmarks.analyze import measure_child, write_long_pass, write_pass

DAY_EPOCHS = 86_400
CPU_TARGET_S = 15.0
RSS_TARGET_MB = 450.0
GROWTH_EPOCHS = (1_000, 100_000)
GROWTH_TARGET_MB = 50.0
TRANSFER_BURN_S = 300.0
TRANSFER_S = 600.0


def write_transfer_pass(path: Path, n_epochs: int) -> Path:
    """A +50 m V-bar hold, a burn at ``TRANSFER_BURN_S`` onto a free-drift course through the
    target in ``TRANSFER_S`` (the capture), then the drift that follows; 0.1 m fixes every
    second about Goggin's Mars orbit (as ``write_long_pass``). The first 1,000 epochs are the
    same for every ``n_epochs`` >= 1,000."""
    from rvops.bodies import MARS, ChiefOrbit
    from rvops.dynamics.cw import propagate_state, two_impulse_transfer

    n = ChiefOrbit.circular(MARS, 479e3, 0.0).mean_motion_rad_s
    x0 = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    dv, _ = two_impulse_transfer(x0, np.zeros(3), n, TRANSFER_S)
    t = np.arange(n_epochs, dtype=float)
    after = propagate_state(x0 + np.r_[0.0, 0.0, 0.0, dv], n, np.maximum(t - TRANSFER_BURN_S, 0.0))
    truth = np.where((t < TRANSFER_BURN_S)[:, None], x0, after)
    return write_pass(path, t, truth, [(TRANSFER_BURN_S, dv, "transfer")], "bench-transfer-pass")


def _analyse(tmp: Path, n_epochs: int, writer=write_long_pass, preload: bool = False) -> dict:
    progress(f"long_pass: writing a {n_epochs}-epoch pass")
    src = writer(tmp / f"pass{n_epochs}.mcap", n_epochs)
    progress("long_pass: analysing it (subprocess)")
    m = measure_child(src, tmp / f"pass{n_epochs}.rrd", "simplified", preload)
    src.unlink()
    return m


def run(quick: bool) -> list[BenchRow]:
    if quick:  # a day-long pass is the point of this suite: it does not shrink
        return [full_run_only("long_pass", f"{DAY_EPOCHS}-epoch 1 Hz pass end to end (simplified)",
                              f"<= {CPU_TARGET_S:g} CPU-s, <= {RSS_TARGET_MB:g} MB")]  # fmt: skip
    n = DAY_EPOCHS
    with tempfile.TemporaryDirectory(prefix="rvops-bench-long-") as tmp:
        tmp = Path(tmp)
        m = _analyse(tmp, n)
        full = not quick
        ok = m["cpu_s"] <= CPU_TARGET_S and m["maxrss_mb"] <= RSS_TARGET_MB
        rows = [
            BenchRow(
                "long_pass", f"{n}-epoch 1 Hz pass end to end (simplified)", m["cpu_s"], m["wall_s"], 1,
                f"<= {CPU_TARGET_S:g} CPU-s, <= {RSS_TARGET_MB:g} MB" if full else "",
                ("PASS" if ok else "OVER") if full else "",
                f"peak RSS {m['maxrss_mb']:.0f} MB; analyse and write (streamed) {m['total_s']:.1f} s "
                f"wall; {1e3 * m['cpu_s'] / n:.3f} ms CPU per epoch incl. start-up; "
                f".rrd {m['rrd_mb']:.0f} MB",
            )
        ]  # fmt: skip
        if full:
            rows += _growth_rows(tmp)
    return rows


def _growth_rows(tmp: Path) -> list[BenchRow]:
    """The growth as ``rvops analyze`` runs (the verdict), and with the short pass's output
    libraries loaded before its batch (the part that grows with the length; no target)."""
    small, large = (_analyse(tmp, k, write_transfer_pass) for k in GROWTH_EPOCHS)
    small_preloaded = _analyse(tmp, GROWTH_EPOCHS[0], write_transfer_pass, preload=True)
    growth = large["maxrss_mb"] - small["maxrss_mb"]
    length_part = large["maxrss_mb"] - small_preloaded["maxrss_mb"]
    name = f"peak RSS growth, {GROWTH_EPOCHS[1]} minus {GROWTH_EPOCHS[0]} epochs"
    regimes = (f"both passes: hold, transfer burn at {TRANSFER_BURN_S:g} s, capture at "
               f"{TRANSFER_BURN_S + TRANSFER_S:g} s, then the longer one drifts away (safe)")  # fmt: skip
    return [
        BenchRow(
            "long_pass", name, None, None, 1, f"<= {GROWTH_TARGET_MB:g} MB",
            verdict(growth, GROWTH_TARGET_MB),
            f"{small['maxrss_mb']:.0f} MB -> {large['maxrss_mb']:.0f} MB; {regimes}",
            value=growth, unit=" MB",
        ),
        BenchRow(
            "long_pass", f"{name}, output libraries loaded first in the short pass", None, None,
            1, "", "",
            f"{small_preloaded['maxrss_mb']:.0f} MB -> {large['maxrss_mb']:.0f} MB; the rest of "
            "the row above is a fixed cost every pass of two or more batches pays",
            value=length_part, unit=" MB",
        ),
    ]  # fmt: skip
