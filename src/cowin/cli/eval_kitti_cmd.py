"""Placeholder while the command is being built (replaced in this session)."""

from cowin.cli._common import user_errors
from cowin.errors import CowinError


@user_errors
def evaluate_kitti() -> None:
    """Not built yet."""
    raise CowinError("evaluate kitti is not built yet")
