"""Impossible run metadata through `rvops analyze`: exit 1 (bad input of the file), one line
naming the file and the key, no outputs (a chief inside the planet is one of them)."""

from __future__ import annotations

import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.cli import main as cli_main
from tests._support import passes


def _analyze(path, capsys) -> tuple[int, list[str]]:
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["analyze", str(path), "--quiet"])
    return exit_info.value.code, capsys.readouterr().err.splitlines()


@pytest.mark.parametrize(
    ("chief", "central_body", "words"),
    [
        (ChiefOrbit(MARS, 1.0), "mars",
         "chief_orbit.a_m: perigee a (1 - e) = 1 m is not above the surface of mars"),
        (ChiefOrbit(MARS, 7e6, 0.6), "mars",
         "chief_orbit.a_m: perigee a (1 - e) = 2.8e+06 m is not above the surface of mars"),
        (ChiefOrbit(MARS, 7e6, 1.2), "mars",
         "chief_orbit.e: expected a number in [0, 1) (a closed orbit), got 1.2"),
        (passes.CHIEF, "venus", "central_body: unknown central body 'venus'; known bodies"),
    ],
    ids=["inside-the-planet", "perigee-below-surface", "hyperbolic", "unknown-body"],
)  # fmt: skip
def test_impossible_chief_is_bad_input_naming_file_and_key(
    tmp_path, capsys, chief, central_body, words
):
    meta = passes.metadata()
    elements = {k: float(getattr(chief, k)) for k in meta.chief_elements}
    meta = type(meta)(**(vars(meta) | {"chief_elements": elements, "central_body": central_body}))
    path = passes.write_pass(tmp_path / "bad.mcap", n=5, meta=meta)
    code, lines = _analyze(path, capsys)
    assert code == 1
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"rvops: error: {path} metadata 'rvops.run': "), lines[0]
    assert words in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.mcap"]
