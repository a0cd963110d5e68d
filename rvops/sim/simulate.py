"""Closed-loop simulation of a rendezvous pass (Goggin & Spencer 2018, Exhibit 1).

truth (hifi: nonlinear two-body + J2 [+ drag], rvops.dynamics.orbit; cw: closed-form HCW)
  → relative-position measurements (Gaussian noise, dropouts, outliers)
  → onboard filter (CWKalmanFilter, or J2UnscentedFilter for hifi on request)
  → guidance plans each burn from the onboard estimate at its planning time
  → execution errors sampled (rvops.dynamics.maneuvers.sample_executed_dv) → truth.

Truth is propagated in one vectorised call per coast arc (between burns) over every
measurement epoch and a finer capture-check grid of the arc. The measurement update loop is
sequential (a filter is). Randomness comes from independent SeedSequence streams (noise,
outliers, execution, faults), so e.g. adding a dropout window leaves all noise draws alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rvops.config.limits import MAX_CAPTURE_CHECKS, MAX_MEASUREMENTS
from rvops.dynamics.cw import propagate_state
from rvops.dynamics.maneuvers import ImpulsiveManeuver, sample_executed_dv
from rvops.errors import ConfigError
from rvops.estimation.acceleration_budget import CW, Dynamics
from rvops.estimation.measurements import PositionMeasurement
from rvops.estimation.navigation import make_navigation_filter
from rvops.frames import lvlh_to_ric, ric_to_lvlh
from rvops.sim.scenario import Scenario
from rvops.sim.schedule import BurnSlot, Schedule, build_schedule, quantize_ns
from rvops.telemetry.records import (
    EventRecord,
    ManeuverRecord,
    MeasurementRecord,
    OnboardEstimateRecord,
    Record,
    RunMetadata,
    TruthRecord,
)
from rvops.telemetry.world import world_metadata

STREAMS = ("noise", "outliers", "execution", "faults")


class _SimulatedFix(PositionMeasurement):
    """A PositionMeasurement built by the simulator from values it already knows are valid:
    ``z`` and ``R`` (RIC) are passed in, skipping the per-record validation (which costs as
    much as the filter step itself; the covariance is validated once per run)."""

    def __init__(self, t_s, position_m, covariance_m2, frame, sensor_id, record, z, R):
        for name, value in (
            ("t_s", t_s),
            ("position_m", position_m),
            ("covariance_m2", covariance_m2),
            ("frame", frame),
            ("sensor_id", sensor_id),
            ("record", record),
            ("z", z),
            ("R", R),
        ):
            object.__setattr__(self, name, value)


_EPS_S = 1e-9  # times closer than this are the same instant


@dataclass
class SimulatedRun:
    """Everything a simulated pass produced, as telemetry records (per topic, time order).

    ``records`` (all topics, log-time order) and ``metadata`` are what ``open_run`` would give
    back after ``write_run``: record times are whole nanoseconds like MCAP log_time.
    """

    scenario: Scenario
    seed: int
    metadata: RunMetadata
    schedule: Schedule
    measurements: list[MeasurementRecord] = field(default_factory=list)
    truth: list[TruthRecord] = field(default_factory=list)
    estimates: list[OnboardEstimateRecord] = field(default_factory=list)
    maneuvers: list[ManeuverRecord] = field(default_factory=list)
    events: list[EventRecord] = field(default_factory=list)
    capture_time_s: float | None = None
    fault_time_s: float | None = None
    end_time_s: float = 0.0

    @property
    def records(self) -> list[Record]:
        """All records in log-time order (ties: event, maneuver, measurement, truth, estimate)."""
        order = {
            EventRecord: 0,
            ManeuverRecord: 1,
            MeasurementRecord: 2,
            TruthRecord: 3,
            OnboardEstimateRecord: 4,
        }
        every = [*self.events, *self.maneuvers, *self.measurements, *self.truth, *self.estimates]
        return sorted(every, key=lambda r: (r.t_s, order[type(r)]))


# ------------------------------------------------------------------------ pieces


def run_metadata(scenario: Scenario, seed: int, schedule: Schedule | None = None) -> RunMetadata:
    """The MCAP ``rvops.run`` metadata of a simulated run (with the capture corridor of the
    ``schedule``'s final approach, if it has one)."""
    s = scenario.safety
    return RunMetadata.from_chief(
        scenario.chief,
        scenario.run.epoch_utc,
        hardbody_radius_m=s.hardbody_radius_m,
        target_box_half_extents_m=s.box_half_extents_m,
        p_fault_per_observation=s.p_fault_per_observation,
        p_fault_per_maneuver=s.p_fault_per_maneuver,
        scenario=scenario.run.name,
        seed=int(seed),
        description=scenario.run.description,
        extra={
            **world_metadata(scenario.run.model, scenario.run.j2, scenario.drag),
            "source": scenario.source,
            "generator": "rvops simulate",
        },
        capture_corridor=None if schedule is None else schedule.capture_corridor,
    )


def check_run_size(scenario: Scenario, t_end_s: float) -> None:
    """ConfigError, before any work, for a run longer than the size limits allow."""
    s = scenario.sensor
    n_meas = max(t_end_s - s.start_s, 0.0) * s.rate_hz
    if not n_meas <= MAX_MEASUREMENTS:
        raise ConfigError(
            f"{scenario.label}: [sensor] rate_hz: {s.rate_hz:g} Hz over a {t_end_s:.6g} s run is "
            f"{n_meas:.3g} measurements, more than the limit of {MAX_MEASUREMENTS}"
        )
    n_checks = t_end_s / scenario.run.capture_check_step_s
    if not n_checks <= MAX_CAPTURE_CHECKS:
        raise ConfigError(
            f"{scenario.label}: [run] capture_check_step_s: {scenario.run.capture_check_step_s:g} s over "
            f"a {t_end_s:.6g} s run is {n_checks:.3g} checks, more than the limit of "
            f"{MAX_CAPTURE_CHECKS}"
        )


def measurement_epochs(scenario: Scenario, t_end_s: float) -> np.ndarray:
    """Measurement epochs start + k / rate (s) up to t_end_s, dropout windows included."""
    s = scenario.sensor
    count = int(np.floor((t_end_s - s.start_s) * s.rate_hz + 1e-9)) + 1
    return quantize_ns(s.start_s + np.arange(max(count, 0)) / s.rate_hz)


def in_dropout(scenario: Scenario, t_s: np.ndarray) -> np.ndarray:
    """True where an epoch falls in a dropout window [t_start, t_end)."""
    mask = np.zeros(t_s.shape, dtype=bool)
    for a, b in scenario.sensor.dropouts_s:
        mask |= (t_s >= a) & (t_s < b)
    return mask


def sensor_errors(scenario: Scenario, t_s: np.ndarray, rng_noise, rng_outliers) -> np.ndarray:
    """Measurement errors (count, 3) m in the sensor frame at t_s (count,): N(0, sigma^2),
    outliers, and a bias step from ``bias_step_t_s`` on (a sensor fault the covariance does not
    describe)."""
    s = scenario.sensor
    count = t_s.size
    err = rng_noise.standard_normal((count, 3)) * s.sigma_m
    if s.outlier_probability > 0.0:
        hit = rng_outliers.random(count) < s.outlier_probability
        err += hit[:, None] * rng_outliers.standard_normal((count, 3)) * s.outlier_sigma_m
    if s.bias_step_t_s is not None:
        err[t_s >= s.bias_step_t_s - _EPS_S] += s.bias_step_m
    return err


def scenario_world(scenario: Scenario) -> Dynamics:
    """The dynamics of the scenario's truth model (the world its filters face)."""
    if scenario.run.model == "cw":
        return CW
    return Dynamics("nonlinear", scenario.run.j2, scenario.drag)


def make_filter(scenario: Scenario):
    """The onboard filter named by [onboard], with the process noise of its acceleration
    budget in the scenario's world unless [onboard] fixes q_m2_s3. It propagates with its own
    model: flight software does not know the simulated truth's forces."""
    o = scenario.onboard
    return make_navigation_filter(
        o.filter,
        scenario.chief,
        scenario_world(scenario),
        q_m2_s3=o.q_m2_s3,
        unmodelled_accel_mps2=o.unmodelled_accel_mps2,
        gate_probability=o.gate_probability,
        initial_velocity_sigma_mps=o.initial_velocity_sigma_mps,
        time_update="model",
    )


def propagate_truth(scenario: Scenario, x0, t0_s: float, t_grid) -> np.ndarray:
    """True states (T, 6) on t_grid (T,) >= t0_s from x0 (6,) at t0_s, with no burns."""
    t_grid = np.asarray(t_grid, dtype=float)
    if scenario.run.model == "cw":
        return propagate_state(x0, scenario.mean_motion_rad_s, t_grid - t0_s)
    from rvops.dynamics.orbit import propagate_relative

    return propagate_relative(
        scenario.chief, x0, t_grid, j2=scenario.run.j2, drag=scenario.drag, t0_s=t0_s
    )


def first_fault_draws(scenario: Scenario, t_meas: np.ndarray, n_slots: int, rng):
    """(time of the first per-observation fault or None, per-burn fault flags (n_slots,))."""
    if scenario.fault is None or not scenario.fault.random:
        return None, np.zeros(n_slots, dtype=bool)
    u_obs = rng.random(t_meas.size)
    u_burn = rng.random(n_slots)
    hits = np.flatnonzero(u_obs < scenario.safety.p_fault_per_observation)
    return (
        float(t_meas[hits[0]]) if hits.size else None,
        u_burn < scenario.safety.p_fault_per_maneuver,
    )


# ------------------------------------------------------------------------ the run


class _Run:
    def __init__(self, scenario: Scenario, seed: int, progress):
        self.scenario, self.seed, self.progress = scenario, seed, progress
        schedule = build_schedule(scenario)
        self.result = SimulatedRun(scenario, seed, run_metadata(scenario, seed, schedule), schedule)
        period = scenario.period_s
        last_burn = max((s.t_s for s in schedule.slots), default=0.0)
        self.t_end = float(
            quantize_ns(scenario.run.duration_s or max(schedule.sequence_end_s, last_burn) + period)
        )
        check_run_size(scenario, self.t_end)
        self.t_meas = measurement_epochs(scenario, self.t_end)
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)]
        self.rng = dict(zip(STREAMS, streams, strict=True))
        self.errors = sensor_errors(scenario, self.t_meas, self.rng["noise"], self.rng["outliers"])
        self.dropout = in_dropout(scenario, self.t_meas)
        self.fault_t, self.burn_faults = first_fault_draws(
            scenario, self.t_meas, len(schedule.slots), self.rng["faults"]
        )
        self.fault_cause = "random_observation" if self.fault_t is not None else None
        if scenario.fault is not None and scenario.fault.t_s is not None:
            self.fault_t, self.fault_cause = float(quantize_ns(scenario.fault.t_s)), "scheduled"
        self.fault_logged = False
        self.filter = make_filter(scenario)
        self.cov = np.diag(scenario.sensor.sigma_m**2)
        check = PositionMeasurement(
            0.0, np.zeros(3), self.cov, scenario.sensor.frame
        )  # validates once
        self.cov_ric = check.R
        self.k_meas = 0  # next measurement epoch index
        self.t, self.x = 0.0, np.array(scenario.chaser_state, dtype=float)
        self.done = False
        self.stop_kind = "duration"

    # -- events ----------------------------------------------------------------------

    def event(self, t_s, kind, text, **data):
        self.result.events.append(EventRecord(float(t_s), kind, text, data))

    def log_fault_until(self, t_s: float) -> None:
        if self.fault_t is not None and not self.fault_logged and self.fault_t <= t_s:
            self.fault_logged = True
            self.result.fault_time_s = self.fault_t
            self.event(
                self.fault_t,
                "fault",
                "loss of manoeuvring: no burn from here on",
                cause=self.fault_cause,
            )

    def faulted(self, t_s: float) -> bool:
        return self.fault_t is not None and t_s >= self.fault_t - _EPS_S

    # -- coasting ----------------------------------------------------------------------

    def coast(self, t_b: float) -> None:
        """Propagate the truth from self.t to t_b; measure and filter on the way."""
        if t_b <= self.t + _EPS_S:
            return
        t_a = self.t
        k0 = self.k_meas
        k1 = int(np.searchsorted(self.t_meas, t_b + _EPS_S, side="left"))
        meas_t = self.t_meas[k0:k1]
        step = self.scenario.run.capture_check_step_s
        check_t = quantize_ns(np.arange(t_a + step, t_b, step))
        grid, inverse = np.unique(np.concatenate([meas_t, check_t, [t_b]]), return_inverse=True)
        grid_ok = grid > t_a + _EPS_S
        X = np.empty((grid.size, 6))
        X[grid_ok] = propagate_truth(self.scenario, self.x, t_a, grid[grid_ok])
        X[~grid_ok] = self.x
        t_stop = self.capture_in(grid, X)
        if t_stop is not None:
            keep = meas_t <= t_stop + _EPS_S
            meas_t, k1 = meas_t[keep], k0 + int(np.count_nonzero(keep))
        for j, t_k in enumerate(meas_t):
            self.measure(k0 + j, t_k, X[inverse[j]])
        self.k_meas = k1
        if t_stop is not None:
            i_stop = int(np.searchsorted(grid, t_stop - _EPS_S))
            self.t, self.x = float(grid[i_stop]), X[i_stop].copy()
            if meas_t.size == 0 or abs(meas_t[-1] - self.t) > _EPS_S:
                self.result.truth.append(TruthRecord(self.t, self.x))
            self.done = self.scenario.run.end == "capture"
            return
        self.t, self.x = float(t_b), X[-1].copy()

    def capture_in(self, grid, X) -> float | None:
        """First grid time the true range is inside the hard-body sphere (logged once)."""
        if self.result.capture_time_s is not None:
            return None
        inside = np.flatnonzero(
            np.linalg.norm(X[:, :3], axis=1) < self.scenario.safety.hardbody_radius_m
        )
        if inside.size == 0:
            return None
        i = int(inside[0])
        t_c = float(grid[i])
        self.log_fault_until(t_c)
        kind = "collision" if self.faulted(t_c) else "capture"
        self.stop_kind = kind
        self.result.capture_time_s = t_c
        self.event(
            t_c,
            kind,
            f"true range {np.linalg.norm(X[i, :3]):.3f} m < hard-body radius",
            range_m=float(np.linalg.norm(X[i, :3])),
        )
        return t_c if self.scenario.run.end == "capture" else None

    def measure(self, k: int, t_k: float, x_true: np.ndarray) -> None:
        self.result.truth.append(TruthRecord(float(t_k), x_true))
        self.log_fault_until(t_k)
        f = self.filter
        if self.dropout[k]:
            if f.initialized:
                f.predict(t_k)
                self.result.estimates.append(OnboardEstimateRecord(float(t_k), f.x, f.P))
            return
        sensor = self.scenario.sensor
        r = x_true[:3] if sensor.frame == "RIC" else ric_to_lvlh(x_true[:3])
        z = r + self.errors[k]
        self.result.measurements.append(
            MeasurementRecord(float(t_k), z, self.cov, sensor.frame, sensor.sensor_id)
        )
        error_ric = self.errors[k] if sensor.frame == "RIC" else lvlh_to_ric(self.errors[k])
        meas = _SimulatedFix(
            float(t_k),
            z,
            self.cov,
            sensor.frame,
            sensor.sensor_id,
            f"simulated measurement #{k}",
            x_true[:3] + error_ric,
            self.cov_ric,
        )
        if f.initialized:
            f.step(meas)
        else:
            f.initialize_from(meas)
        self.result.estimates.append(OnboardEstimateRecord(float(t_k), f.x, f.P))

    # -- burns -------------------------------------------------------------------------

    def burn(self, index: int, slot: BurnSlot) -> None:
        self.log_fault_until(slot.t_s)
        if self.faulted(slot.t_s):
            return
        f = self.filter
        if not f.initialized:
            raise ConfigError(
                f"{self.scenario.label}: phase {slot.phase!r}: burn at t = {slot.t_s} s "
                "before the first measurement (no onboard estimate yet)"
            )
        f.predict(slot.t_s)
        dv = np.asarray(slot.plan(f.x.copy()), dtype=float)
        ex = self.scenario.execution
        if self.burn_faults[index]:
            self.fault_t, self.fault_cause = slot.t_s, "random_maneuver"
            self.log_fault_until(slot.t_s)
            self._record_maneuver(slot, dv, executed=None)
            return
        executed = sample_executed_dv(
            dv, ex.magnitude_sigma_frac, ex.pointing_sigma_rad, self.rng["execution"]
        )
        self.x[3:] += executed  # an impulsive Delta-v adds to the RIC velocity at fixed position
        f.apply_maneuver(
            ImpulsiveManeuver(slot.t_s, dv, ex.magnitude_sigma_frac, ex.pointing_sigma_rad)
        )
        self._record_maneuver(slot, dv, executed)

    def _record_maneuver(self, slot, dv, executed) -> None:
        """Log the commanded burn; ``executed`` is the executed Delta-v, None if it failed."""
        ex = self.scenario.execution
        extra = {} if executed is None else {"executed_dv_mps": executed}
        self.result.maneuvers.append(
            ManeuverRecord(
                slot.t_s,
                dv,
                "RIC",
                ex.magnitude_sigma_frac,
                ex.pointing_sigma_rad,
                kind=slot.kind,
                executed=executed is not None,
                **extra,
            )  # fmt: skip
        )

    # -- main loop ---------------------------------------------------------------------

    def run(self) -> SimulatedRun:
        sched = self.result.schedule
        for start in sched.phase_starts:
            if start.t_s <= self.t_end:
                self.event(
                    start.t_s,
                    "phase",
                    f"phase {start.name} ({start.type})",
                    name=start.name,
                    type=start.type,
                )
        for index, slot in enumerate(sched.slots):
            if slot.t_s > self.t_end:
                break
            self.coast(slot.t_s)
            self.report()
            if self.done:
                break
            self.burn(index, slot)
        if not self.done:
            self.coast(self.t_end)
        self.log_fault_until(self.t)
        self.result.end_time_s = self.t
        reason = self.stop_kind if self.done else "duration"
        self.result.events = [e for e in self.result.events if e.t_s <= self.t + _EPS_S]
        self.event(self.t, "end", f"end of simulation ({reason})", reason=reason)
        self.result.events.sort(key=lambda e: e.t_s)
        self.report()
        return self.result

    def report(self) -> None:
        if self.progress is not None:
            self.progress(min(self.t / self.t_end, 1.0))


def simulate(
    scenario: Scenario, seed: int | None = None, progress: bool | Callable[[float], None] = False
) -> SimulatedRun:
    """Fly the scenario once and return the run in memory (nothing is written).

    ``seed`` overrides run.seed. ``progress``: False (silent), True (a tqdm bar on stderr) or a
    callable ``progress(fraction)`` called as simulated time advances.
    """
    seed = scenario.run.seed if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError(f"{scenario.label}: seed must be an integer >= 0, got {seed!r}")
    if progress is True:
        from rvops.progress import progress_bar

        with progress_bar(1000, f"simulate {scenario.run.name}", unit="‰") as bar:
            return _Run(
                scenario, int(seed), lambda f: bar.update(max(int(f * 1000) - bar.n, 0))
            ).run()
    return _Run(scenario, int(seed), progress or None).run()


def write_run(result: SimulatedRun, path) -> None:
    """Write a simulated pass to MCAP (atomic: the file appears only when complete)."""
    from rvops.telemetry.mcap_io import RunWriter

    with RunWriter(path, result.metadata) as writer:
        for record in result.records:
            writer.write(record)
