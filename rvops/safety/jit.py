"""How rvops compiles its numba kernels: cheap to compile, one specialisation, on first use.

Compile time on an empty cache is set by the size of the numba IR each kernel produces, so
helpers are separate functions (LLVM inlines the small ones; numba-level ``inline="always"``
types the IR twice and copies it to every call site), without the Python and C-callable
wrappers a helper never needs, and with numpy's error model (no division-by-zero branches).
Kernels are compiled on first call and cached beside the source (``cache=True``), stamped
with every source they may compile from (``rvops.safety.kernel_cache``): every kernel module
imports this one before it defines a kernel, which installs that stamp.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np
from numpy.typing import ArrayLike, DTypeLike

from rvops.safety import kernel_cache

kernel_cache.install()

F = TypeVar("F", bound=Callable[..., Any])
# exp(x) is +0 for x below ln(2^-1075) ~ -745.13. libm gets there through its underflow
# path, ~4x the cost of an ordinary exp (29 against 7 ns a call here, measured): a kernel
# tests x against this first, skips the work the 0 multiplies, and has the same bits.
EXP_ZERO_BELOW = -746.0
_HELPER: dict[str, Any] = {
    "error_model": "numpy",
    "no_cpython_wrapper": True,
    "no_cfunc_wrapper": True,
}


def contiguous(a: ArrayLike, dtype: DTypeLike = float) -> np.ndarray:
    """A kernel argument as ONE array type (C-contiguous, float64 unless told): every call
    then reuses the one compiled specialisation."""
    return np.ascontiguousarray(a, dtype=dtype)


def helper(py_func: F) -> F:
    """A function called only from compiled kernels."""
    return cast(F, numba.njit(**_HELPER)(py_func))


@helper
def nan_max(x: float, y: float) -> float:
    """np.maximum for scalars in a kernel: NaN if either is NaN."""
    if x != x or y != y:
        return math.nan
    return x if x >= y else y


@helper
def nan_min(x: float, y: float) -> float:
    """np.minimum for scalars in a kernel: NaN if either is NaN."""
    if x != x or y != y:
        return math.nan
    return x if x <= y else y


def inlined_helper(py_func: F) -> F:
    """A helper copied into its caller's IR: only for a small one called from one or two
    places in a hot loop, where a call would cost more than the copy (array arguments are
    reference-counted across a call LLVM did not inline)."""
    return cast(F, numba.njit(inline="always", error_model="numpy")(py_func))


def compiled_on_first_call(signature: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """numba.njit(signature, cache=True, error_model="numpy"), compiled (or loaded from the
    disk cache) when first called rather than at import: ONE specialisation whatever the
    arrays' layouts (a strided view and a contiguous copy would otherwise compile twice), and
    only the kernels a run uses are compiled."""

    def wrap(py_func: Callable[..., None]) -> Callable[..., None]:
        compiled: Callable[..., None] | None = None

        def call(*args: object) -> None:
            nonlocal compiled
            if compiled is None:
                compiled = numba.njit(signature, cache=True, error_model="numpy")(py_func)
            compiled(*args)

        return call

    return wrap
