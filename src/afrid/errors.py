"""The exception hierarchy: every error afrid raises on purpose is an :class:`AfridError`.

Each class also inherits the builtin a caller would expect (``ValueError`` for bad values,
``TypeError`` for wrong types, ``OSError`` for unreadable files), so library users can catch
either. The command line catches :class:`AfridError` once and shows it without a traceback.
"""

__all__ = [
    "AfridError",
    "FileFormatError",
    "SchemaError",
    "DataError",
    "ModelError",
    "IdentificationError",
    "DesignError",
    "LogFormatError",
    "PathError",
    "OutputError",
    "AfridWarning",
    "BatchError",
]


class AfridError(Exception):
    """Base class of every error afrid raises on purpose."""


class FileFormatError(AfridError, OSError):
    """A file cannot be read as Parquet (missing, truncated, not Parquet)."""


class SchemaError(AfridError, ValueError):
    """A file is Parquet but not the kind, columns, types or version afrid expects."""


class DataError(AfridError, ValueError):
    """Signal values are unusable: NaN, non-uniform time, out of physical range."""


class ModelError(AfridError, ValueError):
    """A model's parameters are inconsistent or the model cannot be used as asked."""


class IdentificationError(AfridError, ValueError):
    """A regression is not identifiable or a structure search has no admissible candidate."""


class DesignError(AfridError, ValueError):
    """An experiment design violates a rule (PRBS clock, levels, order)."""


class LogFormatError(AfridError, ValueError):
    """An ECU log is truncated, corrupted or has no usable channel."""


class PathError(AfridError, ValueError):
    """A path name that is neither ``air`` nor ``fuel`` (or a signal that drives neither)."""


class OutputError(AfridError, OSError):
    """An output cannot be written (a folder, a missing or read-only folder, a full disk)."""


class AfridWarning(UserWarning):
    """A result that is valid but probably not what was meant (shown as ``warning: ...``)."""


class BatchError(AfridError, RuntimeError):
    """Tasks of a batch failed (each named in the message), or its scheduler is unusable."""
