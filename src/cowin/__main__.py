"""``python -m cowin``: the command line, also what ``torchrun ... -m cowin train`` runs."""

from cowin.cli import app

app()
