"""What to do with one pass: the analysis model, where the estimates come from, the config.

``AnalysisOptions`` is what ``rvops analyze`` parses from its flags and ``--config`` file and
what every pipeline stage reads (``rvops.replay.read`` / ``stages`` / ``assemble``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal, get_args

from rvops.errors import ConfigError
from rvops.replay.config import AnalysisConfig

if TYPE_CHECKING:
    from rvops.safety.predictor import PredictionModel

# simplified = CW Kalman filter + CW prediction (Goggin's simplified model); hifi = J2
# unscented filter + ROE prediction with J2 + unscented re-evaluation (docs/safety.md).
AnalysisModel = Literal["simplified", "hifi"]
ANALYSIS_MODELS: tuple[AnalysisModel, ...] = get_args(AnalysisModel)
# reprocess = re-run the filter on the measurements; onboard = assess /rvops/onboard_estimate.
EstimateSource = Literal["reprocess", "onboard"]
ESTIMATE_SOURCES: tuple[EstimateSource, ...] = get_args(EstimateSource)
# The free-drift prediction model each analysis model uses (``rvops.safety.predictor``).
PREDICTION_MODEL_OF: dict[AnalysisModel, PredictionModel] = {"simplified": "cw", "hifi": "roe"}


@dataclass(frozen=True)
class AnalysisOptions:
    """How to analyse one pass (CLI flags; ``config`` holds the --config TOML values)."""

    model: AnalysisModel = "simplified"
    estimates: EstimateSource = "reprocess"
    config: AnalysisConfig = field(default_factory=AnalysisConfig)
    topic: str | None = None  # ROS 2 measurement topic; None: rvops's own layout
    frame: str | None = None  # ROS 2 frame override
    maneuver_topic: str | None = None  # ROS 2 Vector3Stamped delta-v topic (--maneuver-topic)
    maneuvers: Path | None = None  # --maneuvers FILE: the burns of an input without them
    recover: bool = False
    quiet: bool = True

    def __post_init__(self):
        if self.model not in ANALYSIS_MODELS:
            raise ConfigError(
                f"--model {self.model!r}: expected one of {', '.join(ANALYSIS_MODELS)}"
            )
        if self.estimates not in ESTIMATE_SOURCES:
            raise ConfigError(
                f"--estimates {self.estimates!r}: expected one of {', '.join(ESTIMATE_SOURCES)}"
            )
