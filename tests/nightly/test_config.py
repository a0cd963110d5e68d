"""The nightly TOML: defaults, path resolution, date override, the run key, bad input."""

from __future__ import annotations

import datetime as dt
from dataclasses import replace
from pathlib import Path

import pytest

from rvops.errors import ConfigError
from rvops.nightly.config import load_nightly_config
from rvops.nightly.keys import config_hash, run_key
from rvops.replay.config import AnalysisConfig

REPO = Path(__file__).resolve().parents[2]


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "sub" / "nightly.toml"
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text, encoding="utf-8")
    return p


def test_shipped_pipeline_resolves_to_the_repository_recordings():
    cfg = load_nightly_config(REPO / "pipelines" / "nightly.toml", date="2026-12-12")
    assert cfg.incoming == REPO / "recordings" / "incoming"
    assert cfg.night_dir == REPO / "recordings" / "2026-12-12"
    assert cfg.history == REPO / "recordings" / "history.parquet"
    assert cfg.options.model == "simplified"
    assert cfg.options.config.grid_points == 1000
    assert cfg.screenshots is False
    assert cfg.workers >= 1


def test_paths_are_relative_to_root_next_to_the_file(tmp_path):
    cfg = load_nightly_config(write(tmp_path, '[nightly]\nroot = ".."\nincoming = "in"\n'))
    assert cfg.incoming == tmp_path / "in"
    assert cfg.output == tmp_path / "recordings"


def test_date_today_is_utc_and_cli_date_wins(tmp_path):
    path = write(tmp_path, '[nightly]\ndate = "2026-01-02"\n')
    assert load_nightly_config(path).date == dt.date(2026, 1, 2)
    assert load_nightly_config(path, date="2026-03-04").date == dt.date(2026, 3, 4)
    today = load_nightly_config(path, date="today").date
    assert today in {
        dt.datetime.now(dt.UTC).date(),
        dt.datetime.now(dt.UTC).date() - dt.timedelta(days=1),
    }


def test_analysis_config_file_is_loaded(tmp_path):
    (tmp_path / "a.toml").write_text("[monitor]\nwarning_threshold = 2e-4\n")
    cfg = load_nightly_config(
        write(tmp_path, '[nightly]\nroot = ".."\n[analysis]\nconfig = "a.toml"\n')
    )
    assert cfg.options.config.warning_threshold == 2e-4


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[nightly]\nworkres = 2\n", r"\[nightly\] workres: unknown key; did you mean 'workers'\?"),
        (
            "[nightly]\nworkers = -1\n",
            r"\[nightly\] workers: expected an integer from 0 to 1024, got -1",
        ),
        (
            "[nightly]\nworkers = true\n",
            r"\[nightly\] workers: expected an integer from 0 to 1024, got true",
        ),
        (
            '[nightly]\ndate = "yesterday"\n',
            r"\[nightly\] date: expected 'today' or YYYY-MM-DD, got .yesterday.",
        ),
        (
            '[nightly]\nreport = "out/r.html"\n',
            r"\[nightly\] report: expected a file name ending in \.html",
        ),
        ("[nightli]\n", r"\[nightli\]: unknown table; did you mean 'nightly'\?"),
        ('[analysis]\nmodel = "exact"\n', r"\[analysis\] model: expected one of"),
        (
            "[analysis.prediction]\ngrid_pts = 3\n",
            r"\[analysis\.prediction\] grid_pts: unknown key; did you mean 'grid_points'\?",
        ),
        (
            '[analysis]\nconfig = "a.toml"\n[analysis.monitor]\nwarning_threshold = 1e-4\n',
            r"both config = FILE and inline",
        ),
        ("[nightly\n", r"not valid TOML"),
    ],
)
def test_bad_config_raises_config_error_naming_the_file(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=message) as info:
        load_nightly_config(path)
    assert str(path) in str(info.value)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nightly config file not found"):
        load_nightly_config(tmp_path / "nope.toml")


def test_key_changes_with_analysis_settings_only(tmp_path):
    base = load_nightly_config(write(tmp_path, "[nightly]\nworkers = 1\n")).options
    other_workers = load_nightly_config(
        write(tmp_path, "[nightly]\nworkers = 2\nscreenshots = true\n")
    ).options
    assert config_hash(base) == config_hash(other_workers)
    changed = replace(base, config=AnalysisConfig(warning_threshold=2e-5))
    assert config_hash(changed) != config_hash(base)
    assert config_hash(replace(base, model="hifi")) != config_hash(base)
    sha = "ab" * 32
    assert run_key(sha, config_hash(base)) != run_key(sha, config_hash(changed))
    assert run_key(sha, config_hash(base)).startswith(sha[:16] + "-")
