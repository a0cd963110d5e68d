"""Seeded fuzzing of ``rvops conjunction`` (in-process, the real CLI): CARA's Alfano CDMs with
one to three lines damaged (a value replaced by a non-finite, extreme, negative or malformed
one, a unit changed, a line deleted, doubled or cut). Whatever the damage: exit 0, 1 or 2, no
traceback; a failure is one ``rvops: error:`` line, a success writes no warning it did not
mean (no numpy warning)."""

from __future__ import annotations

import random
from collections import Counter
from pathlib import Path

import pytest

from tests._support.cli import run_cli_clean

pytestmark = pytest.mark.slow

DATA = Path(__file__).resolve().parents[1] / "data" / "alfano_2009"
SEED = 20261218
N_MESSAGES = 150
BAD_VALUES = (
    "NaN", "inf", "-inf", "1e300", "-1e300", "1e-300", "0", "-0", "-1", "1e4", "abc", "",
    "1e400", "2000-13-01T00:00:00", "99999999999999999999", "1.0.0",
)  # fmt: skip
UNITS = ("", "[km]", "[m]", "[x]")


def damage(lines: list[str], rng: random.Random) -> None:
    """One damaged line of ``lines``, in place."""
    i = rng.randrange(len(lines))
    r = rng.random()
    if r < 0.15:
        del lines[i]
    elif r < 0.25:
        lines.insert(i, lines[i])
    elif r < 0.3:
        lines[i] = lines[i][: rng.randrange(len(lines[i]) + 1)]
    elif "=" in lines[i]:
        key, rest = lines[i].split("=", 1)
        parts = rest.split()
        unit = parts[1] if len(parts) > 1 and rng.random() < 0.8 else rng.choice(UNITS)
        lines[i] = f"{key}= {rng.choice(BAD_VALUES)} {unit}"


def test_damaged_cdms_never_crash_or_warn(tmp_path):
    rng = random.Random(SEED)
    sources = sorted(DATA.glob("*.cdm"))
    outcomes: Counter = Counter()
    for k in range(N_MESSAGES):
        lines = rng.choice(sources).read_text().splitlines()
        for _ in range(rng.choice([1, 1, 2, 3])):
            damage(lines, rng)
        cdm = tmp_path / f"c{k:03d}.cdm"
        cdm.write_text("\n".join(lines) + "\n")
        run = run_cli_clean(["conjunction", cdm, "--mc-samples", "0"], cdm.name)
        context = f"{cdm.name}: {run.err}"
        if run.code:
            assert len(run.err_lines) == 1, context
            assert run.err_lines[0].startswith("rvops: error: "), context
        outcomes[run.code] += 1
    print(f"CDM fuzz outcomes (exit code: messages): {dict(sorted(outcomes.items()))}")
    assert outcomes[0] >= N_MESSAGES // 10, outcomes  # both sides of the contract are exercised
    assert outcomes[1] >= N_MESSAGES // 2, outcomes
