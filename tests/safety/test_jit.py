"""What the compiled kernels' shortcuts rely on (``rvops.safety.jit``), and their disk cache
stamped with every source they compile (``rvops.safety.kernel_cache``)."""

import math
import os
import shutil
import subprocess
import sys

import numpy as np

from rvops.safety import kernel_cache
from rvops.safety.jit import EXP_ZERO_BELOW


def test_exp_is_zero_wherever_a_kernel_skips_it():
    # a kernel returns 0 (or skips a term the exp multiplies) below the cut without calling
    # exp: bit for bit what the call would give, in libm's scalar exp and numpy's
    below = np.r_[np.linspace(EXP_ZERO_BELOW - 2000.0, EXP_ZERO_BELOW, 20001), -np.inf]
    assert all(math.exp(x) == 0.0 and math.copysign(1.0, math.exp(x)) == 1.0 for x in below)
    assert np.all(np.exp(below) == 0.0)
    assert math.exp(-745.0) > 0.0  # the cut is within a unit of where exp reaches 0


def test_kernels_are_stamped_with_every_source_they_compile():
    from rvops.safety import entry_rate_band, sphere_bounds
    from rvops.safety.pc import kernels

    sources = {
        p.relative_to(kernel_cache.PACKAGE_DIR).as_posix() for p in kernel_cache.kernel_sources()
    }
    # the helpers of other modules a kernel inlines, and the constants it freezes
    assert {"safety/entry_rate_kernel.py", "safety/jit.py", "safety/ellipsoid.py"} <= sources
    for kernel in (entry_rate_band._band, sphere_bounds._areas, kernels._expectation):
        locator = kernel._cache._impl.locator
        assert isinstance(locator, kernel_cache.LOCATORS)
        assert locator.get_source_stamp()[1] == kernel_cache.kernel_sources_stamp()


_PROBE_KERNEL = """
import numba

from rvops.safety.jit import helper
from rvops.safety.probe_helper import VALUE, twice


@numba.njit(cache=True)
def probe():
    return twice(VALUE)


print(probe())
"""


def test_a_changed_helper_module_recompiles_the_kernels_that_use_it(tmp_path):
    # a throwaway package with rvops's jit and a kernel calling a helper of another module:
    # after the helper module alone changes, the kernel's cached code must not be reused
    pkg = tmp_path / "rvops"
    (pkg / "safety").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "safety" / "__init__.py").write_text("")
    for name in ("jit.py", "kernel_cache.py"):
        shutil.copy(kernel_cache.PACKAGE_DIR / "safety" / name, pkg / "safety" / name)
    (pkg / "safety" / "probe_kernel.py").write_text(_PROBE_KERNEL)
    helper_file = pkg / "safety" / "probe_helper.py"
    helper_src = "from rvops.safety.jit import helper\n\nVALUE = {}\n\n\n@helper\ndef twice(x):\n    return {} * x\n"
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "NUMBA_CACHE_DIR": ""}

    def run() -> str:
        out = subprocess.run([sys.executable, "-c", "import rvops.safety.probe_kernel"],
                             env=env, cwd=tmp_path, capture_output=True, text=True, check=True)  # fmt: skip
        return out.stdout.strip()

    helper_file.write_text(helper_src.format(1, 2))
    assert run() == "2"
    assert list((pkg / "safety" / "__pycache__").glob("probe_kernel.probe-*.nbi"))  # cached
    assert run() == "2"
    helper_file.write_text(helper_src.format(1, 3))  # the helper's body
    assert run() == "3"
    helper_file.write_text(helper_src.format(5, 3))  # a constant the kernel freezes
    assert run() == "15"
