"""``rvops bench --only long_pass``: a day of 1 Hz navigation, generated on the fly and analysed.

The pass (86,400 epochs: a +50 m V-bar hold, then the radial hop onto the target, 0.1 m fixes
every second, ``analyze.write_long_pass``) is written to a temporary MCAP, never committed,
and ``rvops analyze`` runs on it in a fresh subprocess: CPU seconds (``resource.getrusage``)
and peak RSS of that process. Targets: <= 15 CPU-s and <= 450 MB for the 86,400-epoch pass;
peak RSS independent of the pass length (100,000 epochs minus 1,000 epochs <= 50 MB).
``--quick`` skips it (one "full run only" row).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from benchmarks import BenchRow, full_run_only, progress, verdict
from benchmarks.analyze import measure_child, write_long_pass

DAY_EPOCHS = 86_400
CPU_TARGET_S = 15.0
RSS_TARGET_MB = 450.0
GROWTH_EPOCHS = (1_000, 100_000)
GROWTH_TARGET_MB = 50.0


def _analyse(tmp: Path, n_epochs: int) -> dict:
    progress(f"long_pass: writing a {n_epochs}-epoch pass")
    src = write_long_pass(tmp / f"pass{n_epochs}.mcap", n_epochs)
    progress("long_pass: analysing it (subprocess)")
    m = measure_child(src, tmp / f"pass{n_epochs}.rrd", "simplified")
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
            small, large = (_analyse(tmp, k) for k in GROWTH_EPOCHS)
            growth = large["maxrss_mb"] - small["maxrss_mb"]
            rows.append(
                BenchRow(
                    "long_pass", f"peak RSS growth, {GROWTH_EPOCHS[1]} minus {GROWTH_EPOCHS[0]} epochs",
                    None, None, 1, f"<= {GROWTH_TARGET_MB:g} MB", verdict(growth, GROWTH_TARGET_MB),
                    f"{small['maxrss_mb']:.0f} MB -> {large['maxrss_mb']:.0f} MB",
                    value=growth, unit=" MB",
                )
            )  # fmt: skip
    return rows
