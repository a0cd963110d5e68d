"""Instantaneous collision probability for a Gaussian relative position: the public face of
``rvops.safety.pc``.

- ``pc_sphere(mean, cov, radius_m)``: P(|r| <= R), accurate (relative 1e-6 where P >= 1e-12);
- ``pc_mad(mean, cov, radius_m)``: Chan's approximation (Goggin eq. 3-9), an indicator only;
- ``pc_box(mean, cov, half_extents_m)``: Posch's box integral;
- ``pc_monte_carlo(mean, cov, radius_m, n_samples, rng)``: estimate and standard error.

Methods, routing and measured accuracy: docs/safety.md.
"""

from rvops.safety.pc.box import pc_box
from rvops.safety.pc.mad import pc_mad
from rvops.safety.pc.monte_carlo import pc_monte_carlo
from rvops.safety.pc.sphere import pc_sphere

__all__ = ["pc_box", "pc_mad", "pc_monte_carlo", "pc_sphere"]
