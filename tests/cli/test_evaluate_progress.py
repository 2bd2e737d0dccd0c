"""``cowin evaluate checkpoint`` shows a progress bar on stderr: at a terminal, or when asked."""

from pathlib import Path

from typer.testing import CliRunner

from cowin.cli import app


def evaluate(checkpoint: Path, *extra: str):
    args = ["evaluate", "checkpoint", "--checkpoint", str(checkpoint), "--device", "cpu", *extra]
    return CliRunner().invoke(app, [*args, "--set", "data.synthetic.val_scenes=2"])


def test_asked_for_a_bar_of_the_frames(tiny_checkpoint: Path) -> None:
    result = evaluate(tiny_checkpoint, "--progress")
    assert result.exit_code == 0, result.output
    last = result.stderr.split("\r")[-1].strip()  # the bar's final state, left on its line
    assert last.startswith("evaluate: 100%") and "2/2 [" in last
    assert "scan/s]" in last or "s/scan]" in last  # tqdm turns the rate round below 1 scan/s
    assert "evaluate:" not in result.stdout  # the table stays clean


def test_no_bar_in_a_pipe_unless_asked(tiny_checkpoint: Path) -> None:
    assert "evaluate:" not in evaluate(tiny_checkpoint).stderr  # not a terminal
    assert "evaluate:" not in evaluate(tiny_checkpoint, "--progress", "--no-progress").stderr
