"""Suite ``machine``: what this machine is and how fast, so that rows of runs on different
machines can be compared.

The targets are CPU seconds on one shared 2-core machine, but sessions run on whatever
machine they get: the same code has measured 2-2.5x apart between two of them. Three fixed
workloads that rvops does not touch (a Python loop, numpy's vectorised exp, a single-threaded
matrix product) and the CPU's SIMD level (numpy's loops and OpenBLAS pick their kernels by
it) say which kind of machine a run had; divide a row by the same workload's ratio between
two runs to compare them.
"""

from __future__ import annotations

import platform

import numpy as np

from benchmarks import BenchRow, measure


def _python_loop() -> int:
    total = 0
    for i in range(2_000_000):
        total += i
    return total


def cpu_description() -> str:
    """CPU model, numpy's best SIMD extension and OpenBLAS's kernel family, when known."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            model = next(
                (line.split(":", 1)[1].strip() for line in f if line.startswith("model name")),
                model,
            )
    except OSError:
        pass
    from threadpoolctl import threadpool_info

    try:  # what numpy.show_runtime() reads
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:
        features = {}
    simd = next((s for s in ("AVX512F", "AVX2", "SSE42", "ASIMD") if features.get(s)), "?")
    blas = ", ".join(
        f"{i['internal_api']} {i.get('architecture') or ''}".strip() for i in threadpool_info()
    )
    return f"{model}; numpy SIMD {simd}; {blas}"


def run(quick: bool = False) -> list[BenchRow]:
    from threadpoolctl import threadpool_limits

    repeat = 5
    rng = np.random.default_rng(0)
    x = rng.random(2_000_000)
    a, b = rng.random((400, 400)), rng.random((400, 400))
    loop = measure(_python_loop, repeat)
    exp = measure(lambda: np.exp(x), repeat)
    with threadpool_limits(1):
        matmul = measure(lambda: a @ b, repeat, number=5)
    return [
        BenchRow("machine", "cpu", None, None, 0, note=cpu_description()),
        BenchRow("machine", "python loop, 2e6 integer additions", loop.cpu_s, loop.wall_s,
                 repeat, note="interpreter speed"),
        BenchRow("machine", "numpy exp of 2e6 floats", exp.cpu_s, exp.wall_s, repeat,
                 note="vectorised transcendental (SIMD loop)"),
        BenchRow("machine", "400x400 matrix product, one thread", matmul.cpu_s, matmul.wall_s,
                 repeat, note="OpenBLAS dgemm"),
    ]  # fmt: skip
