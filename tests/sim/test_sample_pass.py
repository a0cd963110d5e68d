"""The shipped sample recordings/sample_pass.mcap is what its documented command makes."""

import json
import shlex
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from rvops.cli import app, main

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "recordings" / "sample_pass.mcap"
MAX_SAMPLE_BYTES = 2 * 1024 * 1024  # the shipped sample stays under 2 MB
# Each numeric field to 1e-5 of its largest value over the pass: numpy's SIMD loops and
# OpenBLAS pick their kernels by CPU (AVX2 on one machine, AVX-512 on another) and differ in
# the last bit, and the closed-loop guidance carries that to <= 3e-7 of a field's scale
# over the pass (measured between two such CPUs); a changed scenario, seed or model moves
# fields by O(1). Topics, schemas, times, sequence numbers and every other field: equal.
PLATFORM_RTOL = 1e-5


def documented_command() -> list[str]:
    """The `rvops simulate ... sample_pass.mcap` line of docs/scenario-format.md."""
    text = (ROOT / "docs" / "scenario-format.md").read_text()
    line = next(
        x for x in text.splitlines() if x.startswith("rvops simulate") and "sample_pass.mcap" in x
    )
    return shlex.split(line)[1:]


def _messages(path: Path):
    with path.open("rb") as f:
        reader = make_reader(f)
        meta = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        msgs = [
            (ch.topic, sc.name, m.log_time, m.publish_time, m.sequence, m.data)
            for sc, ch, m in reader.iter_messages(log_time_order=True)
        ]
    return meta, msgs


def _fields(messages) -> dict[str, list]:
    """topic + JSON path -> the field's values over the pass, in message order."""
    out: dict[str, list] = {}

    def walk(value, name: str) -> None:
        if isinstance(value, dict):
            for key, v in value.items():
                walk(v, f"{name}.{key}")
        elif isinstance(value, list):
            for i, v in enumerate(value):
                walk(v, f"{name}[{i}]")
        else:
            out.setdefault(name, []).append(value)

    for topic, *_, data in messages:
        walk(json.loads(data), topic)
    return out


def _is_number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def test_sample_pass_regenerates_message_by_message(tmp_path):
    args = documented_command()
    out = tmp_path / "sample_pass.mcap"
    args[args.index("recordings/sample_pass.mcap")] = str(out)
    scenario = next(a for a in args if a.endswith(".toml"))
    args[args.index(scenario)] = str(ROOT / scenario)
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert SAMPLE.stat().st_size < MAX_SAMPLE_BYTES
    meta_new, new = _messages(out)
    meta_old, old = _messages(SAMPLE)
    assert meta_new == meta_old
    assert len(new) == len(old) > 1000
    for k, (a, b) in enumerate(zip(new, old, strict=True)):
        assert a[:5] == b[:5], f"message #{k} differs: {a[:3]} vs {b[:3]}"
    fields_new, fields_old = _fields(new), _fields(old)
    assert fields_new.keys() == fields_old.keys()
    for name, values in fields_old.items():
        got = fields_new[name]
        if all(_is_number(v) for v in values + got):
            ref = np.asarray(values, float)
            tol = PLATFORM_RTOL * float(np.max(np.abs(ref)))
            np.testing.assert_allclose(
                np.asarray(got, float), ref, rtol=0.0, atol=tol, err_msg=name
            )
        else:
            assert got == values, name
    topics = {m[0] for m in new}
    assert topics == {
        "/rvops/relative_position",
        "/rvops/truth",
        "/rvops/onboard_estimate",
        "/rvops/maneuver",
        "/rvops/event",
    }


def test_cli_reports_a_bad_scenario_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[run]\nmodel = 'cw'\n")
    with pytest.raises(SystemExit) as exit_info:
        main(["simulate", str(bad), "-o", str(tmp_path / "x.mcap"), "--quiet"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == f"rvops: error: {bad}: [chief]: required table is missing"
    assert not (tmp_path / "x.mcap").exists()
