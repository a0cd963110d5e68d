"""``rvops plan`` file formats: PLAN.toml in (``plan_file``), PLAN.json and the exported
scenario out (``documents``). The planner itself is ``rvops.guidance.safe_lp``."""
