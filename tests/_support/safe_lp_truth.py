"""Independent propagation of Breger-How plans for the planner tests: coast arcs with cw_stm,
thrust arcs by integrating the HCW ODE (cw_matrix) with solve_ivp, never the planner's own
matrices (rvops.guidance.safe_lp_build / safe_discretize)."""

import numpy as np
from scipy.integrate import solve_ivp

from rvops.dynamics.cw import cw_matrix, cw_stm

SAMPLES_PER_STEP = 40  # truth grid: 7.9 s, twice as fine as the planner's 20 per step
ODE_TOL = 1e-11  # solve_ivp rtol/atol: position errors ~1e-8 m, far below the 0.1 m margin


def _arc(n, x, accel, duration, n_samples):
    """One step of length duration from x with constant accel (m/s^2): states at n_samples
    equally spaced times in (0, duration], and the end state."""
    t = np.arange(1, n_samples + 1) * duration / n_samples
    if not np.any(accel):
        states = np.einsum("tij,j->ti", cw_stm(n, t), x)
        return states, states[-1]
    A = cw_matrix(n)
    sol = solve_ivp(
        lambda _, y: A @ y + np.concatenate([np.zeros(3), accel]),
        (0.0, duration),
        x,
        t_eval=t,
        rtol=ODE_TOL,
        atol=ODE_TOL,
        method="DOP853",
    )
    return sol.y.T, sol.y[:, -1]


def truth_abort(problem, x0, dv_nominal, T, safe_dv, steps_after):
    """Positions (steps_after * SAMPLES_PER_STEP, 3) after a failure at step T, and the end
    state: nominal ZOH accelerations before T, then the safe sequence (per-step delta-v / dt),
    then coasting."""
    n, dt = problem.n_rad_s, problem.dt_s
    x = np.asarray(x0, float)
    for k in range(T):
        _, x = _arc(n, x, dv_nominal[k] / dt, dt, 1)
    out = []
    for j in range(steps_after):
        accel = safe_dv[j] / dt if j < len(safe_dv) else np.zeros(3)
        states, x = _arc(n, x, accel, dt, SAMPLES_PER_STEP)
        out.append(states[:, :3])
    return (np.concatenate(out) if out else np.zeros((0, 3))), x


def truth_nominal_steps(problem, dv_nominal):
    """Nominal states x_0..x_N at the plan steps, propagated independently."""
    xs = [np.asarray(problem.x0, float)]
    for k in range(problem.steps):
        xs.append(_arc(problem.n_rad_s, xs[-1], dv_nominal[k] / problem.dt_s, problem.dt_s, 1)[1])
    return np.array(xs)


def collides(problem, positions) -> bool:
    return bool(np.any(problem.target.contains(positions)))


def colliding_steps(problem, r, safe_dv, steps_after, fail_steps):
    """Failure steps whose abort (nominal before T, then safe_dv, then coasting) enters the
    target region within steps_after steps."""
    return [
        T
        for T in fail_steps
        if collides(problem, truth_abort(problem, problem.x0, r.dv_mps, T, safe_dv, steps_after)[0])
    ]
