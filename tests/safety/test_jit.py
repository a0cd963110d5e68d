"""What the compiled kernels' shortcuts rely on (``rvops.safety.jit``)."""

import math

import numpy as np

from rvops.safety.jit import EXP_ZERO_BELOW


def test_exp_is_zero_wherever_a_kernel_skips_it():
    # a kernel returns 0 (or skips a term the exp multiplies) below the cut without calling
    # exp: bit for bit what the call would give, in libm's scalar exp and numpy's
    below = np.r_[np.linspace(EXP_ZERO_BELOW - 2000.0, EXP_ZERO_BELOW, 20001), -np.inf]
    assert all(math.exp(x) == 0.0 and math.copysign(1.0, math.exp(x)) == 1.0 for x in below)
    assert np.all(np.exp(below) == 0.0)
    assert math.exp(-745.0) > 0.0  # the cut is within a unit of where exp reaches 0
