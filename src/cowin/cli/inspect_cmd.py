"""Placeholder while the command is being built (replaced in this session)."""

from cowin.cli._common import user_errors
from cowin.errors import CowinError


@user_errors
def inspect() -> None:
    """Not built yet."""
    raise CowinError("inspect is not built yet")
