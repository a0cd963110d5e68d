"""``rvops bench --only analyze``: the whole ``rvops analyze`` on a long pass, end to end.

Target (issue 6): a 10,000-epoch pass, one-rev horizon, 1,000-point grid, simplified model,
read + filter + assess + monitor + risk + writing the .rrd/.parquet/.json in <= 20 s, peak
memory <= 1 GB, .rrd <= 100 MB. The hifi model's time is reported too (no target).

Each analysis runs in a fresh subprocess so that its peak RSS (``resource.getrusage``,
ru_maxrss) is its own and not this process's. The pass is a Goggin-like sequence written with
rvops's RunWriter: a +50 m V-bar hold, a radial-impulse hop to the target (CW truth), 1 Hz
fixes with 0.1 m noise, so every safety state and every recording entity is exercised.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks import BenchRow

TARGET_S = 20.0
TARGET_RSS_MB = 1024.0
TARGET_RRD_MB = 100.0
EPOCH_UTC = "2030-01-01T00:00:00Z"


def write_long_pass(path: Path, n_epochs: int, dt_s: float = 1.0) -> Path:
    """A hold-then-hop pass of ``n_epochs`` fixes every ``dt_s`` about Goggin's Mars orbit."""
    from rvops.bodies import MARS, ChiefOrbit
    from rvops.dynamics.cw import propagate_state, radial_hop_dv
    from rvops.telemetry.mcap_io import RunWriter
    from rvops.telemetry.records import ManeuverRecord, MeasurementRecord, RunMetadata, TruthRecord

    chief = ChiefOrbit.circular(MARS, 479e3, 0.0)
    n = chief.mean_motion_rad_s
    meta = RunMetadata.from_chief(
        chief, EPOCH_UTC, hardbody_radius_m=1.0, target_box_half_extents_m=(1.0, 1.0, 1.0),
        p_fault_per_observation=1e-4, p_fault_per_maneuver=1e-4, scenario="bench-long-pass", seed=0,
    )  # fmt: skip
    t = np.arange(n_epochs) * dt_s
    t_hop = 0.37 * t[-1]
    x0 = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    dv = np.array([float(radial_hop_dv(-50.0, n)), 0.0, 0.0])  # half-rev hop to the target
    hop = x0 + np.r_[0.0, 0.0, 0.0, dv]
    truth = np.where(
        (t < t_hop)[:, None],
        x0,
        propagate_state(hop, n, np.maximum(t - t_hop, 0.0)),
    )
    rng = np.random.default_rng(0)
    z = truth[:, :3] + rng.normal(0.0, 0.1, (n_epochs, 3))
    cov = np.eye(3) * 0.01
    with RunWriter(path, meta) as w:
        w.write(ManeuverRecord(float(t_hop), dv, "RIC", 0.015, 0.015, "radial_impulse", True))
        for i in range(n_epochs):
            w.write(MeasurementRecord(float(t[i]), z[i], cov, "RIC", "lidar"))
            w.write(TruthRecord(float(t[i]), truth[i], "RIC"))
    return path


_CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from rvops.replay.analyze import analyze_run, write_outputs
from rvops.replay.options import AnalysisOptions
from rvops.replay.config import AnalysisConfig
src, out, model = sys.argv[1], sys.argv[2], sys.argv[3]
t0 = time.perf_counter()
cfg = AnalysisConfig(horizon_revs=1.0, grid_points=1000)
result = analyze_run(src, AnalysisOptions(model=model, config=cfg, quiet=True))
t1 = time.perf_counter()
rrd, _, _ = write_outputs(result, out)
t2 = time.perf_counter()
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"analyze_s": t1 - t0, "write_s": t2 - t1, "total_s": t2 - t0,
                  "cpu_s": ru.ru_utime + ru.ru_stime,
                  "epochs": len(result.epochs), "rrd_mb": Path(rrd).stat().st_size / 1e6,
                  "maxrss_mb": ru.ru_maxrss / 1024}))
"""


def measure(src: Path, out: Path, model: str) -> dict:
    """Run one analysis in a subprocess; wall time includes interpreter start and imports."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(src), str(out), model],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"analyze benchmark ({model}) failed: {proc.stderr.strip()[-500:]}")
    values = json.loads(proc.stdout.strip().splitlines()[-1])
    values["wall_s"] = wall
    return values


def run(quick: bool) -> list[BenchRow]:
    n_simple = 2000 if quick else 10_000
    # hifi is ~100x slower per epoch: a shorter pass, reported per epoch
    n_hifi = 100 if quick else 500
    rows = []
    with tempfile.TemporaryDirectory(prefix="rvops-bench-analyze-") as tmp:
        tmp = Path(tmp)
        src = write_long_pass(tmp / "long.mcap", n_simple)
        m = measure(src, tmp / "simplified.rrd", "simplified")
        ok = (
            m["wall_s"] <= TARGET_S
            and m["maxrss_mb"] <= TARGET_RSS_MB
            and m["rrd_mb"] <= TARGET_RRD_MB
        )
        rows.append(
            BenchRow(
                "analyze",
                f"simplified {n_simple} epochs end to end",
                m["wall_s"],
                1,
                target=f"<= {TARGET_S:g} s" if not quick else "(quick size)",
                note=(
                    f"{'OK' if ok else 'OVER'}: analyse {m['analyze_s']:.2f} s + write {m['write_s']:.2f} s "
                    f"(+ start-up), CPU {m['cpu_s']:.1f} s, peak RSS {m['maxrss_mb']:.0f} MB (<= 1024), "
                    f".rrd {m['rrd_mb']:.1f} MB (<= 100)"
                ),
            )
        )
        src_h = write_long_pass(tmp / "long_hifi.mcap", n_hifi)
        h = measure(src_h, tmp / "hifi.rrd", "hifi")
        rows.append(
            BenchRow(
                "analyze",
                f"hifi {n_hifi} epochs end to end",
                h["wall_s"],
                1,
                target="(reported)",
                note=(
                    f"analyse {h['analyze_s']:.2f} s + write {h['write_s']:.2f} s, CPU {h['cpu_s']:.1f} s, "
                    f"{1e3 * h['analyze_s'] / n_hifi:.1f} ms/epoch, peak RSS {h['maxrss_mb']:.0f} MB"
                ),
            )
        )
    return rows
