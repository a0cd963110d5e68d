"""``rvops analyze BAG.mcap --maneuvers FILE.toml``: the burns of an input that carries none.

The file holds the ``/rvops/maneuver`` records of docs/mcap-schema.md §3 as an array of
tables, same field names, units and bounds (docs/mcap-schema.md §7):

    [[maneuver]]
    t_s = 3662.0                     # s since the run epoch
    dv_mps = [0.00215, 0.0, 0.0]     # delta-v, m/s, in ``frame``
    frame = "RIC"                    # or "LVLH" (default "RIC")
    magnitude_sigma_frac = 0.015     # optional; default [ros2] maneuver_magnitude_sigma_frac
    pointing_sigma_rad = 0.015       # optional; default [ros2] maneuver_pointing_sigma_rad
    kind = "hop"                     # optional, default "other"
    executed = true                  # optional; false = commanded but not performed
"""

from __future__ import annotations

import re
from pathlib import Path

from rvops.config.limits import MAX_FILE_MANEUVERS
from rvops.config.table import TableReader
from rvops.config.toml_file import read_toml
from rvops.replay.config import AnalysisConfig
from rvops.telemetry.bounds import (
    MAX_AFTER_EPOCH_S,
    MAX_BEFORE_EPOCH_S,
    MAX_DV_MPS,
    MAX_MAGNITUDE_SIGMA_FRAC,
    MAX_POINTING_SIGMA_RAD,
)
from rvops.telemetry.records import ManeuverRecord
from rvops.telemetry.schema import FRAMES

KIND_PATTERN = r"^[a-z][a-z0-9_]*$"


def load_maneuvers(path: str | Path, cfg: AnalysisConfig) -> list[ManeuverRecord]:
    """The manoeuvre records of the file, in time order (ConfigError naming file and entry)."""
    top = TableReader(read_toml(path, "manoeuvre file"), str(path))
    entries = top.elements("maneuver")
    top.finish()
    if len(entries) > MAX_FILE_MANEUVERS:
        top.fail("[[maneuver]]", f"{len(entries)} entries, more than {MAX_FILE_MANEUVERS}")
    out = []
    for k, r in enumerate(entries):
        kind = r.string("kind", "other", nonempty=True)
        if not re.fullmatch(KIND_PATTERN, kind):
            r.fail("kind", f"expected {KIND_PATTERN}, got {kind!r}")
        out.append(
            ManeuverRecord(
                t_s=r.number("t_s", min_value=-MAX_BEFORE_EPOCH_S, max_value=MAX_AFTER_EPOCH_S),
                dv_mps=r.vector("dv_mps", 3, min_value=-MAX_DV_MPS, max_value=MAX_DV_MPS),
                frame=r.string("frame", "RIC", choices=FRAMES),
                magnitude_sigma_frac=r.number(
                    "magnitude_sigma_frac",
                    cfg.maneuver_magnitude_sigma_frac,
                    min_value=0.0,
                    max_value=MAX_MAGNITUDE_SIGMA_FRAC,
                ),
                pointing_sigma_rad=r.number(
                    "pointing_sigma_rad",
                    cfg.maneuver_pointing_sigma_rad,
                    min_value=0.0,
                    max_value=MAX_POINTING_SIGMA_RAD,
                ),
                kind=kind,
                executed=r.boolean("executed", True),
                index=k,
                record=f"{path} [[maneuver]] #{k + 1}",
            )
        )
        r.finish()
    out.sort(key=lambda m: m.t_s)
    for first, second in zip(out, out[1:]):
        # a burn listed twice would be applied twice: the file is refused, not guessed at
        if first.t_s == second.t_s:
            top.fail(
                "[[maneuver]]",
                f"{first.record.rsplit(' ', 1)[-1]} and {second.record.rsplit(' ', 1)[-1]} are "
                f"both at t_s = {first.t_s:g} (one burn listed twice? give each burn once, its "
                "dv_mps the total)",
            )
    return out
