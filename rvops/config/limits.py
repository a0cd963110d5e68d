"""Upper limits of every size setting, checked when a file is read (before any work starts).

Each limit is far above what a real study needs and far below what exhausts memory or runs
for days on one machine; the docs page of each format lists them (docs/analysis-config.md,
docs/scenario-format.md, docs/trade.md, docs/planning.md, docs/nightly.md).
"""

# rvops analyze (--config, [analysis] of a trade or nightly file)
MAX_GRID_POINTS = 100_000  # per predicted horizon; arrays are (epochs in a batch, points, 6)
MAX_HORIZON_REVS = 100.0  # prediction horizon in chief revolutions
MAX_HORIZON_MC_SAMPLES = 1_000_000  # per epoch; 1e6 gives a 1-sigma error of 3e-6 at p = 1e-5
MAX_SEED = 2**63 - 1  # seeds are stored as int64 (MCAP metadata, tables)
MAX_ARC_POINTS = 10_000  # points per arc in the recording
MAX_ARCS = 1_000_000  # arcs in the recording
MAX_ARC_ELLIPSOIDS = 100  # ellipsoids per arc in the recording
MAX_CONSECUTIVE_WARNINGS = 1_000_000
MAX_FILE_MANEUVERS = 1_000_000  # entries of an `rvops analyze --maneuvers` file
MAX_NAV_WINDOW_FIXES = 10_000  # navigation integrity windows (fixes); the loop keeps them in memory

# rvops simulate (scenario files)
MAX_MEASUREMENTS = 2_000_000  # sensor rate x run length (one record object each)
MAX_CAPTURE_CHECKS = 20_000_000  # run length / capture_check_step_s (truth grid points)
MAX_PHASE_BURNS = 10_000  # burns of one phase: vbar_hops n, ei_spiral n_maneuvers, straight line

# rvops trade
MAX_TASKS = 1_000_000  # points x seeds: a typo in a range must not enqueue billions of tasks
MAX_BATCH_SIZE = 100_000  # tasks per Dask task

# rvops plan (PLAN.toml)
MAX_PLAN_STEPS = 1_000  # N, and every other step count (steps per orbit, horizon, sequences)
MAX_CHECK_SUBSTEPS = 1_000  # samples per step on the abort check grid
MAX_CHECK_SAMPLES = 2_000_000  # N x longest abort horizon x check_substeps
MAX_ZOH_SUBIMPULSES = 1_000  # impulses per plan step in the exported scenario

# rvops nightly
MAX_WORKERS = 1_024
