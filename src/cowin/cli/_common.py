"""What every command shares: user errors become one line on stderr and exit code 2."""

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import typer

from cowin.errors import CowinError

P = ParamSpec("P")
R = TypeVar("R")


def user_errors(func: Callable[P, R]) -> Callable[P, R]:
    """Turn a `CowinError` raised by a command into ``error: <message>`` and exit code 2."""

    @functools.wraps(func)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return func(*args, **kwargs)
        except CowinError as err:
            typer.echo(f"error: {err}", err=True)
            raise typer.Exit(code=2) from None

    return wrapper
