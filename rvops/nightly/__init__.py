"""The nightly batch: find new passes, analyse them in parallel, keep history, build the report."""
