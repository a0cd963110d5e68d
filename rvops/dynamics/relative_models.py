"""Which linear relative-motion model a chief orbit allows, and warnings when one is misused.

HCW (``cw``) and the linear ROE map (``roe``, Posch eq. 1; D'Amico's near-circular form)
linearise about a CIRCULAR reference orbit. On an eccentric chief their position error over
one revolution is about 3.5 e of the relative motion (measured against the two-body STM of
``kepler.kepler_relative_stm`` for 1 m / 1 mm/s initial offsets, 8 phases of the chief:
0.35 % at e = 1e-3, 3.6 % at 1e-2, 19 % at 0.05; tests/dynamics/test_relative_models.py),
and it grows with the horizon. On Alfano's GEO cases (e = 0.012) HCW moves the horizon Nc by
0.8-3.2 %; on the Molniya cases (e = 0.74) by 12-15 %.

So above ``CIRCULAR_E_MAX`` (per revolution of horizon) the prediction switches to
``kepler``, the exact linearisation of two-body relative motion about the chief's own
elliptic orbit (valid for any e < 1; J2 and drag are not in it). ``cw`` uses the Keplerian
mean motion n = sqrt(mu / a^3), not the instantaneous rate h / r^2: the HCW period is then
the chief's, so the drift accumulated over whole revolutions is right and the error within a
revolution is the O(e) above.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rvops.bodies import ChiefOrbit

# e x horizon revolutions above which HCW / linear ROE are outside their validity
CIRCULAR_E_MAX = 1e-3
ModelRequest = Literal["auto", "cw", "roe", "kepler"]
MODEL_REQUESTS: tuple[str, ...] = ("auto", "cw", "roe", "kepler")
CIRCULAR_MODELS = ("cw", "roe")


@dataclass(frozen=True)
class ModelChoice:
    """The prediction model used, what was asked for, why it was switched (notes) and what is
    used outside its validity (warnings)."""

    model: str
    requested: str
    eccentricity: float
    warnings: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()


def circular_enough(chief: ChiefOrbit, horizon_revs: float = 1.0) -> bool:
    """Whether HCW / linear ROE are valid on this chief over ``horizon_revs`` revolutions."""
    return chief.e * max(float(horizon_revs), 1.0) <= CIRCULAR_E_MAX


def choose_prediction_model(
    chief: ChiefOrbit, default: str, request: str = "auto", horizon_revs: float = 1.0
) -> ModelChoice:
    """``auto``: ``default`` (the analysis model's: cw or roe) where the chief is circular
    enough, else ``kepler``. An explicit request is honoured, with a warning if it is a
    circular model on an eccentric chief."""
    ok = circular_enough(chief, horizon_revs)
    if request == "auto":
        model = default if ok or default not in CIRCULAR_MODELS else "kepler"
        notes = () if model == default else (_switched(chief, default, horizon_revs),)
        return ModelChoice(model, request, chief.e, notes=notes)
    notes = (
        () if ok or request not in CIRCULAR_MODELS else (_outside(chief, request, horizon_revs),)
    )
    return ModelChoice(request, request, chief.e, notes)


def filter_warnings(
    chief: ChiefOrbit, analysis_model: str, time_update: str = "world"
) -> tuple[str, ...]:
    """The navigation filter's validity: the simplified model's Kalman filter is HCW, unless
    its time update runs in the pass's world (nonlinear about the propagated chief, any e)."""
    if analysis_model == "simplified" and time_update == "model" and not circular_enough(chief):
        return (
            f"the simplified model's CW Kalman filter assumes a circular chief; this one has "
            f"e = {chief.e:.3g} > {CIRCULAR_E_MAX:g}: its time update is off by ~{3.5 * chief.e:.1%} "
            f"of the motion per revolution (use --model hifi)",
        )
    return ()


def _switched(chief: ChiefOrbit, default: str, revs: float) -> str:
    return (
        f"prediction model {default} assumes a circular chief; e = {chief.e:.3g} x "
        f"{max(revs, 1.0):g} rev > {CIRCULAR_E_MAX:g}, so the two-body (kepler) model is used "
        f"(J2 and drag are not in it)"
    )


def _outside(chief: ChiefOrbit, model: str, revs: float) -> str:
    return (
        f"prediction model {model} used outside its validity: e = {chief.e:.3g} x "
        f"{max(revs, 1.0):g} rev > {CIRCULAR_E_MAX:g} (position error ~{3.5 * chief.e * max(revs, 1.0):.1%} "
        f"of the relative motion); the kepler model is valid for any e"
    )
