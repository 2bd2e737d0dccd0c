"""Placeholder while the command is being built (replaced in this session)."""

from cowin.cli._common import user_errors
from cowin.errors import CowinError


@user_errors
def evaluate_waymo() -> None:
    """Not built yet."""
    raise CowinError("evaluate waymo is not built yet")
