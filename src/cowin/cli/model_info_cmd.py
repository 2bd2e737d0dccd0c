"""Placeholder while the command is being built (replaced in this session)."""

from cowin.cli._common import user_errors
from cowin.errors import CowinError


@user_errors
def model_info() -> None:
    """Not built yet."""
    raise CowinError("model_info is not built yet")
