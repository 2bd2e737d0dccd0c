"""Placeholder while the command is being built (replaced in this session)."""

import typer

app = typer.Typer(help="Score predictions with the paper's metrics.", no_args_is_help=True)
