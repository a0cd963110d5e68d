"""``rvops export``: an analysed pass as CCSDS messages (docs/ccsds.md, "Writing").

- ``NAME.oem``: the estimated relative trajectory, chaser relative to target in the target's
  RTN frame (= rvops' RIC), with its covariance at every epoch;
- ``NAME.episodeK.cdm``: one CDM per WARNING/ABORT episode (a maximal run of epochs in
  either state), at the episode's maximum Pc: TCA = the instant of that maximum, the relative
  state and covariance there (the epoch's estimate carried to TCA by the model the pass was
  analysed with: the CW state transition for Goggin's simplified model, the unscented
  transform through two-body + J2 for hifi), miss distance, Pc with its method, the
  hard-body radius.

Reads the epoch table and summary that ``rvops analyze`` wrote (given the .rrd, the
.summary.json or the .epochs.parquet), or analyses an MCAP in memory first.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from rvops.bodies import ChiefOrbit, get_body
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.orbit import chief_state_at
from rvops.errors import InputError
from rvops.frames import ric_to_inertial
from rvops.replay.output_set import output_paths, output_set_problem
from rvops.replay.tables import covariance_column
from rvops.safety.predictor import unscented_states
from rvops.telemetry.ccsds import (
    CdmObject,
    Conjunction,
    Ephemeris,
    write_cdm,
    write_oem,
)

EPISODE_STATES = ("WARNING", "ABORT")
PC_METHOD = "RVOPS-PC-SPHERE"  # not a SANA method name: the comment says what it is
ORIGINATOR = "RVOPS"


@dataclass(frozen=True)
class AnalysedRun:
    """What export needs of an analysed pass: its summary and epoch table."""

    name: str
    summary: dict
    table: pl.DataFrame


def load_analysed(path: Path, options=None) -> AnalysedRun:
    """The summary and epoch table of ``path`` (an .rrd, .summary.json or .epochs.parquet
    written by ``rvops analyze``), or of an MCAP analysed in memory."""
    path = Path(path)
    if path.suffix == ".mcap":
        from rvops.replay.analyze import analyze_run
        from rvops.replay.tables import epoch_table, summary

        result = analyze_run(path, options)
        return AnalysedRun(path.stem, summary(result), epoch_table(result))
    for suffix in (".summary.json", ".epochs.parquet", ".rrd"):
        if path.name.endswith(suffix):
            stem = path.with_name(path.name[: -len(suffix)])
            break
    else:
        raise InputError(f"{path}: expected an .mcap, .rrd, .summary.json or .epochs.parquet")
    _, parquet, summary_path = output_paths(stem.with_name(stem.name + ".rrd"))
    for p in (parquet, summary_path):
        if not p.is_file():
            raise InputError(f"{path}: {p.name} is missing beside it (run rvops analyze)")
    try:
        doc = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read its outputs ({' '.join(str(exc).split())})") from exc
    # the files as the summary was written with them (a damaged or mixed set is refused) and
    # the summary's fields as its schema says: the messages take numbers from both
    if problem := output_set_problem(summary_path, doc):
        raise InputError(problem)
    try:
        table = pl.read_parquet(parquet)
    except (OSError, pl.exceptions.PolarsError) as exc:
        raise InputError(f"{path}: cannot read its outputs ({' '.join(str(exc).split())})") from exc
    if "epoch_utc" not in doc or covariance_column(0, 1) not in table.columns:
        raise InputError(
            f"{summary_path}: written by an older rvops (no epoch_utc or full covariance): "
            "analyse the pass again"
        )
    return AnalysedRun(stem.name, doc, table)


def episodes(states: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) epoch index of every maximal run of WARNING/ABORT epochs."""
    from rvops.series import true_runs

    return true_runs(np.isin(np.asarray(states, dtype=str), EPISODE_STATES))


def covariances(table: pl.DataFrame) -> np.ndarray:
    """(N, 6, 6) covariance from the table's 21 columns."""
    P = np.zeros((table.height, 6, 6))
    for i in range(6):
        for j in range(i, 6):
            P[:, i, j] = P[:, j, i] = table[covariance_column(i, j)].to_numpy()
    return P


def states(table: pl.DataFrame) -> np.ndarray:
    return table.select([f"{a}_hat" for a in ("x", "y", "z", "vx", "vy", "vz")]).to_numpy()


def epoch_ns(run: AnalysedRun) -> int:
    return int(np.datetime64(run.summary["epoch_utc"].rstrip("Z"), "ns").astype(np.int64))


def chief_of(run: AnalysedRun) -> ChiefOrbit:
    return ChiefOrbit(get_body(run.summary["central_body"]), **run.summary["chief_orbit"])


def relative_ephemeris(run: AnalysedRun) -> Ephemeris:
    """The estimated relative trajectory (RTN about the target) with its covariances."""
    t_ns = epoch_ns(run) + np.round(run.table["t_s"].to_numpy() * 1e9).astype(np.int64)
    s = run.summary
    return Ephemeris(
        object_name="CHASER",
        object_id=s.get("run_id") or run.name,
        center="TARGET",
        frame="RTN",
        epoch_ns=t_ns,
        states_m=states(run.table),
        cov_epoch_ns=t_ns,
        covs_m2=covariances(run.table),
        cov_frames=("RTN",) * run.table.height,
        comments=(
            f"rvops {s.get('rvops_version', '')} estimate of the chaser relative to the target "
            f"({s.get('scenario', '')}, model {s.get('model', '')}), input sha256 "
            f"{s.get('input_sha256', '')}",
            "REF_FRAME RTN = the target's radial / in-track / cross-track frame (rvops RIC); "
            "velocities are rates in that rotating frame",
        ),
    )


def conjunction(run: AnalysedRun, first: int, last: int, number: int) -> Conjunction:
    """The CDM content of one episode, at its maximum Pc."""
    t = run.table
    pc = t["pc_max"].to_numpy()[first : last + 1]
    k = first + int(np.nanargmax(pc))
    t_k = float(t["t_s"][k])
    tca_s = float(t["pc_max_time_s"][k])
    chief = chief_of(run)
    hifi = run.summary.get("model") == "hifi"
    x, P = state_at_tca(chief, t_k, states(t)[k], covariances(t[k : k + 1])[0], tca_s, hifi)
    target = chief_state_at(chief, np.array([tca_s]), j2=hifi)[0]
    chaser = ric_to_inertial(target, x)
    s = run.summary
    return Conjunction(
        message_id=f"{s.get('run_id') or run.name}-episode{number}",
        tca_ns=epoch_ns(run) + round(tca_s * 1e9),
        relative_state_m=x,
        collision_probability=float(pc[k - first]),
        method=PC_METHOD,
        hardbody_radius_m=float(s["hardbody_radius_m"]),
        orbit_center=str(s["central_body"]).upper(),
        target=CdmObject("OBJECT1", "TARGET", target, np.zeros((6, 6)), maneuverable="NO"),
        chaser=CdmObject("OBJECT2", "CHASER", chaser, P, maneuverable="YES"),
        comments=(
            f"episode {number}: {t['state'][first]} at MET {float(t['t_s'][first]):.1f} s to "
            f"{t['state'][last]} at MET {float(t['t_s'][last]):.1f} s; maximum Pc at the "
            f"estimate of MET {t_k:.1f} s",
            f"Pc method {PC_METHOD}: 3D Gaussian integral of the relative position over the "
            "combined hard-body sphere at TCA (rvops pc_sphere; Goggin & Spencer 2018)",
            f"HBR = {float(s['hardbody_radius_m']):g} m (combined hard-body radius, sphere)",
            "OBJECT2 carries the relative covariance (RTN of OBJECT1), OBJECT1 none: their sum "
            "is rvops' relative covariance; state vectors in the body-centred inertial frame "
            "of the chief elements",
        ),
    )


def state_at_tca(
    chief: ChiefOrbit, t_s: float, x: np.ndarray, P: np.ndarray, tca_s: float, hifi: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The estimate (x, P) of epoch t_s carried to tca_s by the analysis' prediction model."""
    if hifi:  # Goggin's hifi re-evaluation: unscented transform through two-body + J2
        mean, cov = unscented_states(t_s, x, P, chief, [tca_s - t_s], j2=True)
        return mean[0], cov[0]
    phi = cw_stm(chief.mean_motion_rad_s, tca_s - t_s)  # Goggin's simplified model (CW)
    return phi @ x, phi @ P @ phi.T


@dataclass(frozen=True)
class Exported:
    oem: Path
    cdms: list[Path]

    def report_line(self) -> str:
        return f"wrote {self.oem} and {len(self.cdms)} CDM(s) (one per WARNING/ABORT episode)"


def export_run(path: Path, out_dir: Path | None = None, options=None) -> Exported:
    """Write NAME.oem and NAME.episodeK.cdm for the pass ``path`` into ``out_dir``."""
    run = load_analysed(Path(path), options)
    out_dir = Path(out_dir) if out_dir is not None else Path(path).parent
    out_dir.mkdir(parents=True, exist_ok=True)
    now_ns = time.time_ns()
    oem = out_dir / f"{run.name}.oem"
    write_oem(oem, relative_ephemeris(run), ORIGINATOR, now_ns)
    cdms = []
    for number, (first, last) in enumerate(episodes(run.table["state"].to_numpy()), start=1):
        cdm = out_dir / f"{run.name}.episode{number}.cdm"
        write_cdm(cdm, conjunction(run, first, last, number), ORIGINATOR, now_ns)
        cdms.append(cdm)
    return Exported(oem, cdms)
