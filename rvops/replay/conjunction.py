"""``rvops conjunction CASE.cdm``: read a CCSDS CDM, assess the conjunction every way
(``rvops.safety.conjunction_assess``), and say it as a table or JSON.

The CDM gives both objects' inertial states at TCA and their covariances in each object's
own RTN axes (``rvops.telemetry.ccsds.read_cdm``: ccsds-ndm-py, docs/ccsds.md); the hard-body
radius comes from ``--hbr-m`` or the comment ``HBR = R`` (CDM 1.0 has no keyword for it).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rvops.bodies import get_body
from rvops.errors import ConfigError, InputError
from rvops.safety.conjunction import rtn_to_inertial_cov
from rvops.safety.conjunction_assess import ConjunctionAssessment, assess_conjunction
from rvops.telemetry.bounds import MAX_DISTANCE_M
from rvops.telemetry.ccsds import read_cdm


@dataclass(frozen=True)
class AssessedCdm:
    path: Path
    message_id: str
    hardbody_radius_m: float
    central_body: str
    assessment: ConjunctionAssessment

    def as_dict(self) -> dict:
        return {
            "cdm": str(self.path),
            "message_id": self.message_id,
            "hardbody_radius_m": self.hardbody_radius_m,
            "central_body": self.central_body,
            **self.assessment.as_dict(),
        }


def assess_cdm(
    path: str | Path,
    hbr_m: float | None = None,
    window_s: float | None = None,
    mc_samples: int = 10_000,
    seed: int = 0,
) -> AssessedCdm:
    """Read the CDM at ``path`` and assess it (InputError / ConfigError name the file)."""
    path = Path(path)
    cdm = read_cdm(path)
    radius = cdm.hardbody_radius_m if hbr_m is None else float(hbr_m)
    if not np.isfinite(radius):
        raise ConfigError(f"{path}: no hard-body radius (comment 'HBR = R' absent): give --hbr-m")
    if not 0.0 < radius <= MAX_DISTANCE_M:
        source = "--hbr-m" if hbr_m is not None else f"{path}: HBR"
        raise ConfigError(f"{source} must be in (0, {MAX_DISTANCE_M:g}] m, got {radius!r}")
    if window_s is not None and not (np.isfinite(window_s) and window_s > 0):
        raise ConfigError(f"--window-s must be > 0, got {window_s!r}")
    if mc_samples < 0:
        raise ConfigError(f"--mc-samples must be >= 0, got {mc_samples!r}")
    try:
        body = get_body(cdm.orbit_center)
    except ConfigError:
        raise InputError(f"{path}: ORBIT_CENTER {cdm.orbit_center} is not a known body") from None
    covs = [rtn_to_inertial_cov(o.state_m, o.cov_rtn) for o in (cdm.target, cdm.chaser)]
    a = assess_conjunction(
        body.mu_m3_s2, cdm.target.state_m, cdm.chaser.state_m, *covs, radius, window_s,
        mc_samples, seed, where=str(path),
    )  # fmt: skip
    return AssessedCdm(path, cdm.message_id, radius, body.name, a)


def _pc(value: float) -> str:
    return "n/a" if not np.isfinite(value) else f"{value:.4e}"


def table(result: AssessedCdm) -> str:
    """The operator's view: one line per estimate, then the recommendation and why."""
    a = result.assessment
    u = a.usage_2d
    rows = [
        ("2D Pc (Foster, short encounter)", _pc(a.pc_2d),
         f"violations: {', '.join(u.violations) or 'none'} (extended {u.extended:.3g}, offset "
         f"{u.offset:.3g}, inaccurate {u.inaccurate:.3g})"),
        ("3D Pc, instantaneous maximum", _pc(a.pc_instant_max), f"at TCA {a.pc_instant_max_time_s:+.0f} s"),
        ("horizon Pc, deterministic (Hall Nc)", _pc(a.nc_entries),
         f"+- {a.nc_entries_err:.2g} (error estimate) expected entries; inside at start "
         f"{_pc(a.pc_inside_start)}; peak rate at TCA {a.peak_rate_time_s:+.0f} s"),
    ]  # fmt: skip
    if a.mc is not None:
        mc = a.mc
        rows.append((
            "horizon Pc, Monte Carlo", _pc(float(mc.p_entered[0])),
            f"+- {float(mc.p_entered_se[0]):.2g} (1 sigma); mean entries "
            f"{float(mc.mean_entries[0]):.4g}; inside at some time {float(mc.p_any[0]):.4g}",
        ))  # fmt: skip
    width = max(len(r[0]) for r in rows)
    lines = [
        f"{result.path}: {result.message_id}, HBR {result.hardbody_radius_m:g} m, miss "
        f"{a.miss_distance_m:.3f} m, relative speed {a.relative_speed_mps:.4g} m/s, window TCA "
        f"{a.window_s[0]:+.0f} .. {a.window_s[1]:+.0f} s (two-body)",
        *(f"  {name:<{width}}  {value:>11}  {note}" for name, value, note in rows),
        f"  trust: {a.recommended} = {_pc(a.recommended_pc)}",
        *(f"    - {r}" for r in a.reasons),
    ]
    return "\n".join(lines)


def as_json(result: AssessedCdm) -> str:
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        if isinstance(v, float | np.floating):
            return float(v) if np.isfinite(v) else None
        if isinstance(v, np.bool_ | np.integer):
            return v.item()
        return v

    return json.dumps(clean(result.as_dict()), indent=2)
