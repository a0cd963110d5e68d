"""Exceptions raised by rvops.

Every error that can reach a user carries a message naming the file, the topic or record
and what was wrong; the CLI prints ``str(error)`` on one line and exits non-zero.
"""


class RvopsError(Exception):
    """Base class of every error rvops raises on purpose."""

    exit_code = 1


class InputError(RvopsError):
    """Bad input data: a file, a record or a value that cannot be used."""


class McapFormatError(InputError):
    """Not an MCAP file, or an empty, truncated or corrupt one."""


class SchemaError(InputError):
    """A message that violates its JSON schema, or an unknown schema version."""


class MissingTopicError(InputError):
    """A topic the analysis needs is absent from the file."""


class MeasurementError(InputError):
    """A measurement with non-finite values or an impossible shape."""


class CovarianceError(InputError):
    """A covariance that is not finite, symmetric and positive definite."""


class TimeOrderError(InputError):
    """Timestamps that go backwards or repeat where that is not allowed."""


class ConfigError(RvopsError):
    """A scenario, trade, plan, nightly or analysis configuration that cannot be used."""

    exit_code = 2


class OutputError(RvopsError):
    """An output that cannot be written: a folder, under a file, in a read-only folder, one of
    the command's inputs, or a write that failed (full disk, file-size limit). Nothing is
    left behind; exit 2 like a usage error (the input is fine)."""

    exit_code = 2


class InfeasibleError(RvopsError):
    """An optimisation problem with no feasible solution."""


class SolverError(RvopsError):
    """A solver that failed or timed out."""


class TradeFailedError(RvopsError):
    """Every task of a trade study failed (the table of failed rows is still written)."""


class LockError(RvopsError):
    """Another process holds the lock (e.g. two nightly batches at once)."""


class MissingExtraError(RvopsError):
    """A command needs an optional part of rvops that is not installed (``pip install
    'rvops[EXTRA]'``)."""

    exit_code = 2


class TradeInterruptedError(RvopsError):
    """A trade study stopped by Ctrl-C (its finished parts are kept for --resume)."""

    exit_code = 130
