"""Seeded value-level fuzzing of ``rvops analyze`` (in-process, the real CLI): the small pass
of the byte fuzz test, written as a valid MCAP file with bad content in one to three places
(``mcap_values``: wrong values and types, missing and extra keys, other schema versions,
shifted times, duplicates, unparsable bodies, broken covariances, dropped topics). Whatever
the content: the exit code is 0, 1 or 2, with no traceback and no numpy warning; a failure is one ``rvops: error:``
line naming the file and leaves only the input; a success leaves one complete output set,
writes only warnings, and a fix it did not use is one it said it skipped.
"""

from __future__ import annotations

import copy
import hashlib
import json
import random
from collections import Counter

import pytest

from rvops.sim.scenario import scenario_from_dict
from rvops.sim.simulate import simulate
from rvops.telemetry import schema as sch
from tests._support import mcap_values, passes
from tests._support.cli import run_cli_clean

pytestmark = pytest.mark.slow

SEED = 20261218
N_PASSES = 300


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """(run metadata, the pass's messages, the fast analysis config)."""
    sim = simulate(scenario_from_dict(passes.FUZZ_SCENARIO, "fuzz.toml"))
    folder = tmp_path_factory.mktemp("value-fuzz")
    messages = mcap_values.messages_of(sim.records, sim.metadata)
    return sim.metadata, messages, passes.fast_config(folder)


def distinct_fixes(messages) -> int:
    """Fix messages a reader should use: exact duplicates count once."""
    seen = {
        (m.log_time, m.raw or json.dumps(m.msg, sort_keys=True))
        for m in messages
        if m.topic == sch.TOPIC_RELATIVE_POSITION
    }
    return len(seen)


def test_bad_message_content_never_crashes_leaves_debris_or_drops_fixes_silently(
    tmp_path, simulated
):
    metadata, good, cfg = simulated
    rng = random.Random(SEED)
    outcomes: Counter = Counter()
    for k in range(N_PASSES):
        messages = copy.deepcopy(good)
        kinds = [
            mcap_values.mutate(messages, rng, metadata.epoch_ns)
            for _ in range(rng.choice([1, 1, 1, 2, 3]))
        ]
        folder = tmp_path / f"p{k:03d}"
        folder.mkdir()
        path = mcap_values.write(folder / "in.mcap", metadata, messages)
        args = ["analyze", path, "-q", "--config", cfg]
        recover = rng.random() < 0.3
        what = f"pass #{k} ({', '.join(kinds)}, recover={recover})"
        run = run_cli_clean([*args, "--recover"] if recover else args, what)
        context = f"{what}: {run.err}"
        names = sorted(p.name for p in folder.iterdir())
        if run.code == 0:
            assert names == passes.FUZZ_OUTPUTS, context
            summary = json.loads((folder / "in.summary.json").read_text())
            for entry in summary["outputs"].values():
                data = (folder / entry["file"]).read_bytes()
                assert hashlib.sha256(data).hexdigest() == entry["sha256"], context
            assert all(line.startswith("rvops: warning: ") for line in run.err_lines), context
            if summary["measurements"] < distinct_fixes(messages):
                assert any("records" in line for line in run.err_lines), context
        else:
            assert len(run.err_lines) == 1, context
            assert run.err_lines[0].startswith(f"rvops: error: {path}"), context
            assert names == ["in.mcap"], context
        outcomes[run.code] += 1
    print(f"value fuzz outcomes (exit code: passes): {dict(sorted(outcomes.items()))}")
    assert outcomes[0] >= N_PASSES // 10, outcomes  # both sides of the contract are exercised
    assert outcomes[1] >= N_PASSES // 2, outcomes
