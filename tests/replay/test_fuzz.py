"""Seeded fuzzing of ``rvops analyze`` (in-process, the real CLI): a small simulated pass
damaged 240 ways (byte flips, truncations, chunk swaps, length-field edits), analysed with or
without ``--recover``; half the damaged files start from a copy without a data section CRC
(as files from other writers come), so that the structural checks face them alone. Whatever
the damage: the exit code is 0, 1 or 2, with no traceback and no numpy or resource warning; a
failure is one ``rvops: error:`` line and leaves only the input; a success leaves the input
and one complete output set; and a success that lost messages says so and counts them.
"""

from __future__ import annotations

import hashlib
import json
import random
from collections import Counter

import pytest

from rvops.sim.scenario import scenario_from_dict
from rvops.sim.simulate import simulate
from rvops.telemetry.mcap_io import RunWriter
from tests._support import mcap_damage, passes
from tests._support.cli import run_cli_clean

pytestmark = pytest.mark.slow

SEED = 20260101
N_MUTATIONS = 240


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """(MCAP bytes in 2 KiB chunks, measurements in it, the fast analysis config)."""
    folder = tmp_path_factory.mktemp("fuzz")
    sim = simulate(scenario_from_dict(passes.FUZZ_SCENARIO, "fuzz.toml"))
    path = folder / "pass.mcap"
    with RunWriter(path, sim.metadata, chunk_size=2048) as w:
        for record in sim.records:
            w.write(record)
    data = path.read_bytes()
    assert len(mcap_damage.chunks(data)) >= 4
    return data, len(sim.measurements), passes.fast_config(folder)


def sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_success(folder, run, n_measurements: int, recover: bool) -> bool:
    """Checks an exit-0 run; returns whether it lost measurements (and said so)."""
    names = sorted(p.name for p in folder.iterdir())
    assert names == passes.FUZZ_OUTPUTS, f"not one complete output set: {names}"
    summary = json.loads((folder / "in.summary.json").read_text())
    for entry in summary["outputs"].values():
        assert sha256(folder / entry["file"]) == entry["sha256"]
    assert all(line.startswith("rvops: warning: ") for line in run.err_lines), run.err
    if summary["measurements"] < n_measurements:  # messages were lost: said and counted
        assert recover, "an analysis without --recover lost measurements silently"
        assert summary["recovered"], summary
        lost = summary["lost_messages"]
        if lost is None:
            assert "lost an unknown number of messages" in summary["recovered"], summary
        else:
            assert lost > 0, summary
        assert any("lost" in line for line in run.err_lines), run.err
    if not recover:
        assert summary["recovered"] is None
        assert summary["lost_messages"] == 0
    return summary["measurements"] < n_measurements


def test_damaged_passes_never_crash_leave_debris_or_lose_messages_silently(tmp_path, simulated):
    data, n_measurements, cfg = simulated
    bases = {"crc": data, "no-crc": mcap_damage.without_data_crc(data)}
    rng = random.Random(SEED)
    outcomes: Counter = Counter()
    for k in range(N_MUTATIONS):
        kind = mcap_damage.MUTATIONS[k % len(mcap_damage.MUTATIONS)]
        base = "crc" if k // len(mcap_damage.MUTATIONS) % 2 == 0 else "no-crc"
        damaged = mcap_damage.mutate(bases[base], kind, rng)
        recover = rng.random() < 0.5
        folder = tmp_path / f"m{k:03d}"
        folder.mkdir()
        (folder / "in.mcap").write_bytes(damaged)
        args = ["analyze", folder / "in.mcap", "-q", "--config", cfg]
        what = f"mutation #{k} ({kind}, {base}, recover={recover})"
        run = run_cli_clean([*args, "--recover"] if recover else args, what)
        context = f"{what}: {run.err}"
        if run.code == 0:
            if check_success(folder, run, n_measurements, recover):
                outcomes["exit 0 with measurements lost (each counted)"] += 1
        else:
            assert len(run.err_lines) == 1, context
            assert run.err_lines[0].startswith("rvops: error: "), context
            assert sorted(p.name for p in folder.iterdir()) == ["in.mcap"], context
        outcomes[(kind, base, "--recover" if recover else "plain", run.code)] += 1
    print("fuzz outcomes (mutation, base file, mode, exit code): count")
    for key, n in sorted(outcomes.items(), key=str):
        print(f"  {key}: {n}")
    assert sum(n for key, n in outcomes.items() if isinstance(key, tuple)) == N_MUTATIONS
