"""The nightly batch configuration (``pipelines/nightly.toml``, documented in docs/nightly.md).

Relative paths resolve against ``[nightly].root``, itself relative to the folder of the TOML
file (default: that folder), so a cron job can run the batch from any working directory.
"""

from __future__ import annotations

import datetime as dt
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rvops.config.limits import MAX_WORKERS
from rvops.config.table import TableReader, show
from rvops.config.toml_file import read_toml
from rvops.errors import ConfigError
from rvops.replay.config import TABLES, config_from_dict, load_config
from rvops.replay.options import ANALYSIS_MODELS, ESTIMATE_SOURCES, AnalysisOptions


@dataclass(frozen=True)
class NightlyConfig:
    """Resolved batch settings: absolute paths, the batch date and the analysis options."""

    source: Path  # the TOML file
    incoming: Path  # folder searched for passes
    glob: str  # pattern relative to ``incoming`` ("*.mcap", "**/*.mcap")
    output: Path  # outputs go to output/<date>/
    history: Path  # parquet of per-run summaries across nights
    report_name: str  # report file name inside output/<date>/
    workers: int  # worker processes (>= 1)
    date: dt.date  # the batch's date (names the output folder)
    screenshots: bool  # Rerun viewer screenshot at the peak-Pc instant (seconds per run)
    options: AnalysisOptions  # how every pass is analysed (part of each run's key)

    @property
    def night_dir(self) -> Path:
        return self.output / self.date.isoformat()

    @property
    def report_path(self) -> Path:
        return self.night_dir / self.report_name

    @property
    def lock_path(self) -> Path:
        return self.output / ".nightly.lock"


def parse_date(text: str, where: str) -> dt.date:
    """``today`` (UTC) or an ISO date YYYY-MM-DD."""
    if text == "today":
        return dt.datetime.now(dt.UTC).date()
    try:
        return dt.date.fromisoformat(text)
    except ValueError:
        raise ConfigError(f"{where}: expected 'today' or YYYY-MM-DD, got {show(text)}") from None


def load_nightly_config(path: str | Path, date: str | None = None) -> NightlyConfig:
    """Read the nightly TOML; ``date`` (CLI --date) overrides ``[nightly].date``."""
    path = Path(path)
    return nightly_from_dict(read_toml(path, "nightly config"), path, date)


def nightly_from_dict(raw: dict[str, Any], source: Path, date: str | None = None) -> NightlyConfig:
    top = TableReader(raw, str(source))
    night = top.child("nightly", {})
    root = (source.parent / night.string("root", ".")).resolve()
    incoming = root / night.string("incoming", "recordings/incoming")
    pattern = _glob(night)
    output = root / night.string("output", "recordings")
    history = root / night.string("history", "recordings/history.parquet")
    report = night.string("report", "report.html")
    if Path(report).name != report or not report.endswith(".html"):
        night.fail("report", f"expected a file name ending in .html, got {show(report)}")
    workers = night.integer("workers", 0, min_value=0, max_value=MAX_WORKERS)
    when = night.string("date", "today")
    screenshots = night.boolean("screenshots", False)
    night.finish()
    analysis = top.child("analysis", {})
    options = _analysis_options(analysis, root)
    top.finish()
    where = f"{source}: [nightly] date" if date is None else "--date"
    day = parse_date(date if date is not None else when, where)
    return NightlyConfig(
        source=source.resolve(),
        incoming=incoming,
        glob=pattern,
        output=output,
        history=history,
        report_name=report,
        workers=workers or (os.cpu_count() or 1),
        date=day,
        screenshots=screenshots,
        options=options,
    )


def _glob(night: TableReader) -> str:
    """The pattern, relative to the incoming folder and staying inside it."""
    pattern = night.string("glob", "*.mcap", nonempty=True)
    if Path(pattern).is_absolute() or ".." in Path(pattern).parts:
        night.fail(
            "glob",
            f"expected a pattern inside the incoming folder (relative, no ..), got {show(pattern)}",
        )
    return pattern


def _analysis_options(table: TableReader, root: Path) -> AnalysisOptions:
    """[analysis]: model, estimates, and either ``config = FILE`` or inline analysis tables."""
    model = table.string("model", "simplified", ANALYSIS_MODELS)
    estimates = table.string("estimates", "reprocess", ESTIMATE_SOURCES)
    inline = {k: v for k, v in table.data.items() if k in TABLES}
    if table.has("config") and inline:
        table.fail(None, "has both config = FILE and inline tables; use one of the two")
    if table.has("config"):
        cfg = load_config(root / table.string("config", nonempty=True))
    else:
        cfg = config_from_dict(inline, source=table.file, path=table.path)
    table.used.update(TABLES)
    table.finish()
    return AnalysisOptions(model=model, estimates=estimates, config=cfg, quiet=True)
