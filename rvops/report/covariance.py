"""The estimate's 3σ position ellipsoids, read back from a recording for the trajectory plots.

The epoch table keeps only the covariance diagonal; the recording keeps the whole ellipsoid
{r : rᵀ C⁻¹ r ≤ k} as half sizes h and a rotation R (docs/recording-layout.md,
``/world/chaser/estimate/cov3sigma``), so M = k C = R diag(h²) Rᵀ is recovered exactly
(float32). A plane's ellipse is the shadow of that ellipsoid: the 2x2 block of M.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ENTITY = "/world/chaser/estimate/cov3sigma"


def read_scaled_covariances(rrd: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t_s (N,), M (N, 3, 3)) with M = k C the squared-radius matrix of each 3σ ellipsoid."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    chunks = RrdReader(str(rrd)).stream().filter(content=ENTITY, is_static=False).to_chunks()
    table = pa.Table.from_batches([c.to_record_batch() for c in chunks])
    t_s = table.column("met").cast(pa.int64()).to_numpy() / 1e9
    half = _first_of_lists(table.column("Ellipsoids3D:half_sizes"), 3)
    quat = _first_of_lists(table.column("Ellipsoids3D:quaternions"), 4)
    R = Rotation.from_quat(quat).as_matrix()  # xyzw, as Rerun stores them
    M = np.einsum("nij,nj,nkj->nik", R, half**2, R)
    order = np.argsort(t_s, kind="stable")
    return t_s[order], M[order]


def _first_of_lists(column, width: int) -> np.ndarray:
    """One instance per row: list<fixed_size_list<float>[width]> -> (N, width) float64."""
    flat = column.combine_chunks().flatten().flatten()
    return np.asarray(flat.to_numpy(zero_copy_only=False), dtype=float).reshape(-1, width)


def pick(t_s: np.ndarray, M: np.ndarray, wanted_t_s: np.ndarray) -> np.ndarray:
    """The ellipsoid of the recorded epoch nearest to each wanted time, (K, 3, 3)."""
    j = np.clip(np.searchsorted(t_s, wanted_t_s), 0, t_s.size - 1)
    i = np.clip(j - 1, 0, t_s.size - 1)
    nearer_left = np.abs(wanted_t_s - t_s[i]) <= np.abs(t_s[j] - wanted_t_s)
    return M[np.where(nearer_left, i, j)]


def ellipse_outline(center: np.ndarray, M2: np.ndarray, points: int = 73) -> np.ndarray:
    """Outlines (K, points, 2) of {u : (u-c)ᵀ M2⁻¹ (u-c) ≤ 1} for centres (K, 2), M2 (K, 2, 2)."""
    L = np.linalg.cholesky(M2 + 1e-30 * np.eye(2))
    a = np.linspace(0.0, 2.0 * np.pi, points)
    circle = np.stack([np.cos(a), np.sin(a)], axis=-1)  # (P, 2)
    return center[:, None, :] + np.einsum("kij,pj->kpi", L, circle)
