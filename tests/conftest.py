"""Suite-wide environment: no Rerun analytics, no display for matplotlib (set before imports)."""

import os

os.environ.setdefault("RERUN_ANALYTICS", "off")
os.environ.setdefault("MPLBACKEND", "Agg")
