"""The world a pass was flown in, as optional ``rvops.run`` keys (docs/mcap-schema.md, §4).

``rvops simulate`` writes what its truth model contained: ``model`` ("hifi": nonlinear
two-body [+ J2] [+ drag]; "cw": closed-form HCW), ``j2`` ("true" / "false") and ``drag`` (a
JSON object of the rvops.dynamics.orbit.DragModel fields). The analysis derives its filters'
process noise from the difference between this world and the filter's model
(rvops.estimation.acceleration_budget). A file without the keys (real telemetry, other
producers) is taken to come from the real environment: two-body + J2 of the central body.
"""

from __future__ import annotations

import dataclasses
import json
from typing import NoReturn

from rvops.dynamics.orbit import DragModel, drag_problem
from rvops.errors import RvopsError, SchemaError
from rvops.estimation.acceleration_budget import CW, Dynamics
from rvops.telemetry.records import RunMetadata

KEY_MODEL, KEY_J2, KEY_DRAG = "model", "j2", "drag"
MODEL_CW, MODEL_HIFI = "cw", "hifi"


def world_metadata(truth_model: str, j2: bool, drag: DragModel | None) -> dict[str, str]:
    """The ``rvops.run`` keys describing a simulated world (module doc)."""
    out = {KEY_MODEL: truth_model}
    if truth_model != MODEL_CW:
        out[KEY_J2] = "true" if j2 else "false"
        if drag is not None:
            out[KEY_DRAG] = json.dumps(dataclasses.asdict(drag))
    return out


def world_of(meta: RunMetadata, where: str) -> Dynamics:
    """The world dynamics of a pass (module doc); SchemaError naming ``where`` and the key."""
    extra = meta.extra
    model = extra.get(KEY_MODEL, MODEL_HIFI)
    if model == MODEL_CW:
        return CW
    if model != MODEL_HIFI:
        _fail(where, KEY_MODEL, model, f"expected {MODEL_HIFI!r} or {MODEL_CW!r}")
    j2_text = extra.get(KEY_J2, "true")
    if j2_text not in ("true", "false"):
        _fail(where, KEY_J2, j2_text, "expected 'true' or 'false'")
    return Dynamics("nonlinear", j2_text == "true", _drag(extra.get(KEY_DRAG), meta, where))


def _drag(text: str | None, meta: RunMetadata, where: str) -> DragModel | None:
    if text is None:
        return None
    names = [f.name for f in dataclasses.fields(DragModel)]
    try:
        values = json.loads(text)
        if not isinstance(values, dict) or sorted(values) != sorted(names):
            raise ValueError
        drag = DragModel(**{k: float(values[k]) for k in names})
    except (ValueError, TypeError, RvopsError):
        _fail(where, KEY_DRAG, text, f"expected a JSON object with the numbers {', '.join(names)}")
    problem = drag_problem(drag, meta.chief_orbit())
    if problem:
        _fail(where, KEY_DRAG, text, problem)
    return drag


def _fail(where: str, key: str, value: str, expected: str) -> NoReturn:
    raise SchemaError(f"{where} metadata 'rvops.run': {key}={value!r}: {expected}")
