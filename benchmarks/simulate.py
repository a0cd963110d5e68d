"""Benchmarks of `rvops simulate` (in memory) and of the MCAP reader on the shipped scenarios."""

from __future__ import annotations

import tempfile
from pathlib import Path

from benchmarks import BenchRow, measure, verdict

SCENARIOS = Path(__file__).resolve().parents[1] / "pipelines" / "scenarios"


def run(quick: bool = False) -> list[BenchRow]:
    from rvops.sim.scenario import load_scenario
    from rvops.sim.simulate import simulate, write_run
    from rvops.telemetry.mcap_io import open_run

    repeat = 5
    rows = []
    for name, model in (
        ("msr_ballistic", "cw"),
        ("msr_four_hops_straight_line", "cw"),
        ("msr_four_hops_straight_line", "hifi"),
    ):
        scn = load_scenario(SCENARIOS / f"{name}.toml", {"run.model": model})
        run_ = simulate(scn)
        t = measure(lambda s=scn: simulate(s), repeat)
        rows.append(
            BenchRow(
                "simulate",
                f"{name} [{model}]",
                t.cpu_s,
                t.wall_s,
                repeat,
                "< 1 s CPU" if model == "cw" else "",
                verdict(t.cpu_s, 1.0) if model == "cw" else "",
                f"{len(run_.records)} records",
            )
        )
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        write_run(run_, path)

        def read_all():
            with open_run(path) as reader:
                return sum(1 for _ in reader.iter_records())

        n = read_all()
        t = measure(read_all, repeat)
        rows.append(
            BenchRow(
                "simulate",
                "read MCAP (validated, per record)",
                t.cpu_s / n,
                t.wall_s / n,
                repeat,
                note=f"{n} records",
            )
        )
    return rows
