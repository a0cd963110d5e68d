"""The recording's layout and styles: application id, view coordinates, entity paths, colours
and the metric series (documented in docs/recording-layout.md; keep them in step:
``RECORDING_LAYOUT_VERSION`` goes up when an entity path or its meaning changes)."""

from __future__ import annotations

import rerun as rr

APPLICATION_ID = "rvops"

# RIC with radial up: x radial = Up, y in-track = Right, z cross-track = Forward (into the
# screen). Right-handed (Up x Right = Forward), so the V-bar runs left-right and R-bar up-down
# as in Goggin's and Breger's plots.
VIEW_COORDINATES = rr.ViewCoordinates.URF

COLOR_ESTIMATE = [33, 150, 243]
COLOR_TRUTH = [158, 158, 158]
COLOR_ACCEPTED = [76, 175, 80]
COLOR_REJECTED = [244, 67, 54]
COLOR_ARC = [255, 152, 0]
COLOR_ELLIPSOID = [33, 150, 243, 160]
COLOR_MAX_PC = [244, 67, 54, 200]
COLOR_ALONG = [255, 193, 7, 120]
COLOR_HARDBODY = [244, 67, 54, 90]
COLOR_BOX = [120, 144, 156]

# log10 of a Pc that underflowed to 0: plotted at this floor so the series has no holes.
LOG10_PC_FLOOR = -30.0

# Entity paths (documented in docs/recording-layout.md).
E_WORLD = "world"
E_HARDBODY = "world/target/hardbody"
E_BOX = "world/target/box"
E_ESTIMATE = "world/chaser/estimate"
E_COV = "world/chaser/estimate/cov3sigma"
E_EST_TRAJ = "world/chaser/estimated_trajectory"
E_TRUTH = "world/chaser/truth"
E_TRUE_TRAJ = "world/chaser/true_trajectory"
E_MEAS = "world/measurements/latest"
E_MEAS_REJ = "world/measurements/rejected"
E_ARC = "world/prediction/arc"
E_ARC_MAXPC = "world/prediction/pc_max_cov3sigma"
E_ARC_ALONG = "world/prediction/along_arc_cov3sigma"
E_STATUS = "status"
E_EVENTS = "events"

SCALARS = {
    # entity -> (series name, colour); drawn as lines
    "metrics/log10_pc/max": ("log10 max Pc", [244, 67, 54]),
    "metrics/log10_pc/mad": ("log10 MAD Pc", [156, 39, 176]),
    "metrics/log10_pc/threshold": ("log10 warning threshold", [97, 97, 97]),
    "metrics/log10_pc/horizon_nc": ("log10 horizon Pc (Hall Nc)", [0, 121, 107]),
    "metrics/pc/max": ("max Pc", [244, 67, 54]),
    "metrics/pc/total_cumulative": ("cumulative total P (Goggin eq. 12)", [33, 33, 33]),
    # lengths in metres
    "metrics/distance/range_m": ("range [m]", [33, 150, 243]),
    "metrics/distance/ellipsoid_distance_m": ("ellipsoid distance [m]", [255, 152, 0]),
    # Goggin's distance indicators, in standard deviations (dimensionless)
    "metrics/sigma/projection_distance_sigma": ("projection distance [σ]", [0, 150, 136]),
    "metrics/sigma/mahalanobis_distance": ("Mahalanobis distance [σ]", [103, 58, 183]),
    "metrics/statistics/nis": ("NIS [-]", [96, 125, 139]),
    "metrics/statistics/nis_window_mean": ("windowed mean NIS [-]", [0, 0, 0]),
    "metrics/statistics/nis_window_limit": ("its chi-square limit [-]", [156, 39, 176]),
    "metrics/filter/position_error_m": ("|position error| vs truth [m]", [233, 30, 99]),
}
# Series that exist only at some epochs (box Pc where the ellipsoid test hits, horizon Pc
# and the other predictor's Pc where computed): drawn as points so that no line bridges the epochs without a value.
SPARSE_SCALARS = {
    "metrics/log10_pc/box": ("log10 box Pc", [255, 152, 0]),
    "metrics/log10_pc/horizon": ("log10 horizon Pc", [121, 85, 72]),
    # where compared (docs/safety.md, "Predictor disagreement")
    "metrics/log10_pc/other_model": ("log10 max Pc, the other predictor", [63, 81, 181]),
}
