"""The project's error types: every bad input ends in one of these, with one clear line.

A `DataFormatError` always names the file and what is wrong with it; the CLI prints its message
and exits with code 2, without a traceback (see `cowin.cli._common.user_errors`).
"""

import warnings
from pathlib import Path


class CowinError(Exception):
    """Base class of every error a user can cause (bad file, bad argument, bad config)."""


class DataFormatError(CowinError):
    """A data file is missing, malformed or inconsistent; the message names the file."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ConfigError(CowinError):
    """A configuration is invalid (unknown key, wrong type, impossible value)."""


class CowinDataWarning(UserWarning):
    """Recoverable data problems (e.g. non-finite points dropped)."""


def warn_data(message: str) -> None:
    """Emit a `CowinDataWarning` attributed to the caller's caller."""
    warnings.warn(message, CowinDataWarning, stacklevel=3)
