"""The collision-probability methods behind ``rvops.safety.probability``, one module per method
or branch of ``pc_sphere`` (docs/safety.md §11)."""
