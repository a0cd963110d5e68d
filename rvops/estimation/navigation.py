"""Build the navigation filter of a pass: the CW Kalman filter or the J2 unscented filter with
the process noise of its unmodelled-acceleration budget in the pass's world (docs/filters.md).

One factory for the simulator's onboard filter and the replay's re-estimation, so both derive
their process noise the same way: from the chief orbit, the world's dynamics (what the truth
or the real environment contains) and the filter's own model; a fixed ``q_m2_s3`` replaces
the budget when given.
"""

from __future__ import annotations

from typing import Literal

from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.errors import ConfigError
from rvops.estimation.acceleration_budget import CW, Dynamics, acceleration_budget
from rvops.estimation.base import (
    DEFAULT_GATE_PROBABILITY,
    DEFAULT_VELOCITY_SIGMA_MPS,
    SequentialFilter,
)
from rvops.estimation.process_noise import ModelCompensation, ProcessNoise
from rvops.estimation.world_dynamics import WorldPropagation

FilterKind = Literal["kf", "ukf"]
# "model": the filter propagates with its own dynamics (CW, two-body + J2); "world": with the
# pass's world dynamics (rvops.estimation.world_dynamics; docs/filters.md)
TimeUpdate = Literal["model", "world"]
TIME_UPDATES: tuple[TimeUpdate, ...] = ("model", "world")
UKF_DYNAMICS = Dynamics("nonlinear", j2=True)  # J2UnscentedFilter's model (no drag)


def default_time_update(model_compensation: ModelCompensation) -> TimeUpdate:
    """The time update a filter gets unless told: its world's, except with Gauss-Markov model
    compensation, which estimates the accelerations of the filter's own model's budget."""
    return "model" if model_compensation == "gauss_markov" else "world"


def filter_dynamics(kind: FilterKind) -> Dynamics:
    """The dynamics model a filter kind propagates with."""
    if kind not in ("kf", "ukf"):
        raise ConfigError(f"navigation filter: kind must be 'kf' or 'ukf', got {kind!r}")
    return CW if kind == "kf" else UKF_DYNAMICS


def process_noise_for(
    kind: FilterKind,
    chief: ChiefOrbit,
    world: Dynamics,
    q_m2_s3: float | None = None,
    unmodelled_accel_mps2: ArrayLike = (0.0, 0.0, 0.0),
    model_compensation: ModelCompensation = "white",
    time_update: TimeUpdate | None = None,
) -> ProcessNoise:
    """A fixed PSD ``q_m2_s3`` on every axis, or (None) the budget of ``kind`` in ``world``
    plus the configured ``unmodelled_accel_mps2`` (3,) RMS per RIC axis, as white noise or
    as Gauss-Markov acceleration states (``model_compensation``, docs/filters.md). With the
    ``world`` time update the filter's model is the world itself: its budget is zero and only
    ``unmodelled_accel_mps2`` remains (None: ``default_time_update``)."""
    if time_update is None:
        time_update = default_time_update(model_compensation)
    _check_time_update(time_update)
    if time_update == "world" and model_compensation != "white":
        raise ConfigError(
            f"navigation filter: model_compensation {model_compensation!r} cannot be combined "
            "with the world time update (its budget is zero)"
        )
    if q_m2_s3 is not None:
        if model_compensation != "white":
            raise ConfigError(
                f"navigation filter: model_compensation {model_compensation!r} needs the "
                "acceleration budget; it cannot be used with a fixed q_m2_s3"
            )
        return ProcessNoise(q_m2_s3)
    model = filter_dynamics(kind) if time_update == "model" else world
    budget = acceleration_budget(chief, world, model, unmodelled_accel_mps2)
    return ProcessNoise(budget=budget, compensation=model_compensation)


def make_navigation_filter(
    kind: FilterKind,
    chief: ChiefOrbit,
    world: Dynamics,
    *,
    q_m2_s3: float | None = None,
    unmodelled_accel_mps2: ArrayLike = (0.0, 0.0, 0.0),
    gate_probability: float | None = DEFAULT_GATE_PROBABILITY,
    initial_velocity_sigma_mps: float = DEFAULT_VELOCITY_SIGMA_MPS,
    model_compensation: ModelCompensation = "white",
    time_update: TimeUpdate | None = None,
) -> SequentialFilter:
    """CWKalmanFilter (``kf``) or J2UnscentedFilter (``ukf``) about ``chief`` with the process
    noise of ``process_noise_for``; ``time_update = "world"`` (None: ``default_time_update``):
    the filter propagates through ``world`` (an extended KF, or the UKF's sigma points in the
    world's dynamics); ``"model"``: through its own dynamics (CW, two-body + J2)."""
    if time_update is None:
        time_update = default_time_update(model_compensation)
    noise = process_noise_for(
        kind, chief, world, q_m2_s3, unmodelled_accel_mps2, model_compensation, time_update
    )
    propagation = WorldPropagation(chief, world) if time_update == "world" else None
    if kind == "kf":
        from rvops.estimation.kalman import CWKalmanFilter

        return CWKalmanFilter(
            chief.mean_motion_rad_s,
            gate_probability=gate_probability,
            initial_velocity_sigma_mps=initial_velocity_sigma_mps,
            process_noise=noise,
            world=propagation,
        )
    from rvops.estimation.ukf import J2UnscentedFilter

    return J2UnscentedFilter(
        chief,
        gate_probability=gate_probability,
        initial_velocity_sigma_mps=initial_velocity_sigma_mps,
        process_noise=noise,
        world=propagation,
    )


def _check_time_update(time_update: str) -> None:
    if time_update not in TIME_UPDATES:
        raise ConfigError(
            f"navigation filter: time_update must be one of {TIME_UPDATES}, got {time_update!r}"
        )
