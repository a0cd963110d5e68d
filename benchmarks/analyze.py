"""``rvops bench --only analyze``: the whole ``rvops analyze`` on a long pass, end to end.

Targets: per epoch of the shipped sample pass (read -> write, simplified, every stage
``rvops analyze`` runs, the horizon Nc and the model comparison included, stage by stage in
this process, CPU medians) <= 0.15 ms; the hifi assessment <= 5 ms per epoch; a 10,000-epoch
pass (one-rev horizon, 1,000-point grid, simplified) end to end in <= 20 CPU-s (the child's
own, start-up included: the machine is shared, so not wall time), peak memory <= 1 GB, .rrd
<= 100 MB, in a fresh subprocess so that its peak RSS (``resource.getrusage``, ru_maxrss) is
its own and not this process's. The pass is a Goggin-like sequence written with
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

from benchmarks import QUICK_REPEAT, BenchRow, Timing, full_run_only, measure, progress, verdict

TARGET_S = 20.0
PER_EPOCH_TARGET_S = 0.15e-3
HIFI_TARGET_S = 5e-3
HIFI_EPOCHS = 200
QUICK_HIFI_EPOCHS = 60
SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample_pass.mcap"
TARGET_RSS_MB = 1024.0
TARGET_RRD_MB = 100.0
EPOCH_UTC = "2030-01-01T00:00:00Z"


def write_long_pass(path: Path, n_epochs: int, dt_s: float = 1.0) -> Path:
    """A hold-then-hop pass of ``n_epochs`` fixes every ``dt_s`` about Goggin's Mars orbit."""
    from rvops.bodies import MARS, ChiefOrbit
    from rvops.dynamics.cw import propagate_state, radial_hop_dv

    n = ChiefOrbit.circular(MARS, 479e3, 0.0).mean_motion_rad_s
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
    return write_pass(path, t, truth, [(float(t_hop), dv, "radial_impulse")], "bench-long-pass")


def write_pass(path: Path, t_s: np.ndarray, truth: np.ndarray, burns: list, scenario: str) -> Path:
    """An MCAP of fixes with 0.1 m noise (seed 0) of ``truth`` (N, 6) at ``t_s`` (N,) about
    Goggin's Mars orbit, with ``burns`` [(t_s, dv_ric_mps, kind)] executed."""
    from rvops.bodies import MARS, ChiefOrbit
    from rvops.telemetry.mcap_io import RunWriter
    from rvops.telemetry.records import ManeuverRecord, MeasurementRecord, RunMetadata, TruthRecord

    meta = RunMetadata.from_chief(
        ChiefOrbit.circular(MARS, 479e3, 0.0), EPOCH_UTC, hardbody_radius_m=1.0,
        target_box_half_extents_m=(1.0, 1.0, 1.0), p_fault_per_observation=1e-4,
        p_fault_per_maneuver=1e-4, scenario=scenario, seed=0,
    )  # fmt: skip
    rng = np.random.default_rng(0)
    z = truth[:, :3] + rng.normal(0.0, 0.1, (t_s.size, 3))
    cov = np.eye(3) * 0.01
    with RunWriter(path, meta) as w:
        for t_burn, dv, kind in burns:
            w.write(ManeuverRecord(float(t_burn), dv, "RIC", 0.015, 0.015, kind, True))
        for i in range(t_s.size):
            w.write(MeasurementRecord(float(t_s[i]), z[i], cov, "RIC", "lidar"))
            w.write(TruthRecord(float(t_s[i]), truth[i], "RIC"))
    return path


# ``rvops analyze`` as the CLI runs it (``analyze_file``: read, filter, assess, monitor and
# write in batches), timed as a whole.
_CHILD = r"""
import json, resource, sys, time
from pathlib import Path
from rvops.replay.analyze import analyze_file
from rvops.replay.options import AnalysisOptions
from rvops.replay.config import AnalysisConfig
src, out, model = sys.argv[1], sys.argv[2], sys.argv[3]
if sys.argv[4] == "preload":  # the output libraries, before the first batch (long_pass)
    import rvops.replay.rerun_log, rvops.replay.tables
t0 = time.perf_counter()
cfg = AnalysisConfig(horizon_revs=1.0, grid_points=1000)
done = analyze_file(src, out, AnalysisOptions(model=model, config=cfg, quiet=True))
t1 = time.perf_counter()
ru = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"total_s": t1 - t0, "cpu_s": ru.ru_utime + ru.ru_stime,
                  "epochs": len(done.result.epochs), "rrd_mb": Path(done.rrd).stat().st_size / 1e6,
                  "maxrss_mb": ru.ru_maxrss / 1024}))
"""


def measure_child(src: Path, out: Path, model: str, preload_outputs: bool = False) -> dict:
    """Run one analysis in a subprocess; wall time includes interpreter start and imports.
    ``preload_outputs``: import the output writers' libraries before the analysis (as
    ``rvops analyze`` has them loaded from its first batch on), so that a one-batch pass's
    peak does not hide them under its batch's freed working set."""
    t0 = time.perf_counter()
    preload = "preload" if preload_outputs else "lazy"
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(src), str(out), model, preload],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"analyze benchmark ({model}) failed: {proc.stderr.strip()[-500:]}")
    values = json.loads(proc.stdout.strip().splitlines()[-1])
    values["wall_s"] = wall
    return values


def _stage_timings(
    path: Path, model: str, repeat: int, whole: bool = True, parts_too: bool = True
) -> tuple[int, dict[str, Timing], dict[str, Timing]]:
    """Per-stage CPU/wall medians of analysing ``path`` in this process (warm): the stages
    ``rvops analyze`` runs, which sum to the whole (read, filter, every later stage as
    ``analyze_pass`` runs them in one batch: assessment, monitor, horizon Nc, model
    comparison, result; write), and two parts of the later stages timed on their own
    (assessment, horizon Nc; not without ``parts_too``). Without ``whole``: read, filter and
    the assessment only."""
    from rvops.replay.analyze import write_outputs
    from rvops.replay.batches import Collector, PassBatches, filtered_in_memory
    from rvops.replay.options import AnalysisOptions
    from rvops.replay.read import read_file
    from rvops.replay.stages import assess, assessment_config_for, estimate, horizon, monitor
    from rvops.safety.states import after_capture

    options = AnalysisOptions(model=model, quiet=True)
    box: dict = {}

    def read():
        box["pass"] = read_file(path, options)

    def filt():
        box["est"] = estimate(box["pass"], options)

    def later():
        fp = filtered_in_memory(box["pass"], box["est"], options.estimates == "reprocess")
        batches = PassBatches(fp, options, True)
        collector = Collector()
        batches.run([collector], max(fp.epochs.rows, 1))
        box["result"] = collector.result(batches)

    def write():
        with tempfile.TemporaryDirectory(prefix="rvops-bench-write-") as tmp:
            write_outputs(box["result"], Path(tmp) / "out.rrd")

    def assessment():
        meta = box["pass"].metadata
        box["cfg"] = assessment_config_for(meta, options)
        a = assess(box["est"], meta.chief_orbit(), box["cfg"])
        box["ended"] = after_capture(monitor(box["est"], a, meta.chief_orbit(), box["cfg"]).states)

    def horizon_nc():  # as the pipeline runs it: not after the capture
        chief = box["pass"].metadata.chief_orbit()
        horizon(box["est"], chief, box["cfg"], options.config, skip=box["ended"])

    stages = {"read": read, "filter": filt, "after the filter": later, "write": write}
    parts = {"assess": assessment, "horizon Nc": horizon_nc}
    if not whole:
        stages, parts = {"read": read, "filter": filt}, {"assess": assessment}
    elif not parts_too:
        parts = {}
    for fn in [*stages.values(), *parts.values()]:
        fn()  # the pipeline once, in order, so every stage has its inputs
    timings = {name: measure(fn, repeat) for name, fn in stages.items()}
    details = {name: measure(fn, repeat) for name, fn in parts.items()}
    return box["est"].t_s.size, timings, details


def _hifi_once_per_pass(path: Path) -> float:
    """CPU seconds a pass's first hifi assessment adds to the warm ones: the chief's
    trajectory chunks and the ROE latitude fit, which later calls take from their caches
    (median of 3, the caches cleared before each)."""
    from rvops.dynamics.orbit import _chief_chunk
    from rvops.dynamics.roe import _fitted_latitude
    from rvops.replay.options import AnalysisOptions
    from rvops.replay.read import read_file
    from rvops.replay.stages import assess, assessment_config_for, estimate

    options = AnalysisOptions(model="hifi", quiet=True)
    pass_input = read_file(path, options)
    est = estimate(pass_input, options)
    meta = pass_input.metadata
    cfg = assessment_config_for(meta, options)

    def cold() -> float:
        _chief_chunk.cache_clear()
        _fitted_latitude.cache_clear()
        c0 = time.process_time()
        assess(est, meta.chief_orbit(), cfg)
        return time.process_time() - c0

    warm = measure(lambda: assess(est, meta.chief_orbit(), cfg), 3).cpu_s
    return max(float(np.median([cold() for _ in range(3)])) - warm, 0.0)


def _per_epoch_rows(repeat: int, hifi_epochs: int, quick: bool) -> list[BenchRow]:
    progress("analyze: the sample pass, stage by stage")
    n, t, part = _stage_timings(SAMPLE, "simplified", repeat, parts_too=not quick)
    cpu = sum(x.cpu_s for x in t.values()) / n
    wall = sum(x.wall_s for x in t.values()) / n
    of_it = ", ".join(f"{k} {1e3 * v.cpu_s / n:.3f}" for k, v in part.items())
    of_it = of_it or "its parts timed apart in a full run only"
    parts = ", ".join(
        f"{k} {1e3 * v.cpu_s / n:.3f}" + (f" (of it: {of_it})" if k == "after the filter" else "")
        for k, v in t.items()
    )
    rows = [
        BenchRow("analyze", "per epoch, sample mix (read -> write, simplified)", cpu, wall, repeat,
                 f"<= {PER_EPOCH_TARGET_S * 1e3:g} ms CPU", verdict(cpu, PER_EPOCH_TARGET_S),
                 f"recordings/sample_pass.mcap, {n} epochs; ms CPU per epoch: {parts}"),
    ]  # fmt: skip
    progress("analyze: hifi assessment")
    with tempfile.TemporaryDirectory(prefix="rvops-bench-hifi-") as tmp:
        src = write_long_pass(Path(tmp) / "hifi.mcap", hifi_epochs)
        n, t, part = _stage_timings(src, "hifi", repeat, whole=False)
        once = _hifi_once_per_pass(src)
    a = part["assess"]
    rows.append(
        BenchRow("analyze", "hifi assessment per epoch", a.cpu_s / n, a.wall_s / n, repeat,
                 f"<= {HIFI_TARGET_S * 1e3:g} ms CPU", verdict(a.cpu_s / n, HIFI_TARGET_S),
                 f"{n}-epoch hold-then-hop pass, ROE scan + UT re-evaluation (J2); filter "
                 f"{1e3 * t['filter'].cpu_s / n:.2f} ms/epoch; warm: a pass's first assessment "
                 f"also integrates the chief and fits its ROE drift once, {once:.2f} CPU-s"),
    )  # fmt: skip
    return rows


def run(quick: bool) -> list[BenchRow]:
    n_simple = 10_000
    if quick:
        rows = _per_epoch_rows(QUICK_REPEAT, QUICK_HIFI_EPOCHS, quick=True)
        return rows + [full_run_only("analyze", f"simplified {n_simple} epochs end to end",
                                     f"<= {TARGET_S:g} CPU-s")]  # fmt: skip
    rows = _per_epoch_rows(5, HIFI_EPOCHS, quick=False)
    with tempfile.TemporaryDirectory(prefix="rvops-bench-analyze-") as tmp:
        tmp = Path(tmp)
        progress(f"analyze: a {n_simple}-epoch pass end to end (subprocess)")
        src = write_long_pass(tmp / "long.mcap", n_simple)
        m = measure_child(src, tmp / "simplified.rrd", "simplified")
        ok = (
            m["cpu_s"] <= TARGET_S
            and m["maxrss_mb"] <= TARGET_RSS_MB
            and m["rrd_mb"] <= TARGET_RRD_MB
        )
        rows.append(
            BenchRow(
                "analyze", f"simplified {n_simple} epochs end to end", m["cpu_s"], m["wall_s"], 1,
                target=f"<= {TARGET_S:g} CPU-s",
                verdict="PASS" if ok else "OVER",
                note=(
                    f"analyse and write {m['total_s']:.2f} s (+ start-up), "
                    f"peak RSS {m['maxrss_mb']:.0f} MB (<= 1024), .rrd {m['rrd_mb']:.1f} MB (<= 100)"
                ),
            )
        )  # fmt: skip
    return rows
