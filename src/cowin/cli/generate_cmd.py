"""``cowin generate``: write a synthetic LiDAR dataset in the KITTI or SemanticKITTI layout."""

import enum
from pathlib import Path
from typing import Annotated

import typer

from cowin.cli._common import user_errors
from cowin.errors import CowinError


class OutputFormat(str, enum.Enum):  # not StrEnum: Python 3.10 is supported
    kitti = "kitti"
    semantickitti = "semantickitti"


@user_errors
def generate(
    format: Annotated[OutputFormat, typer.Option("--format", help="On-disk layout to write.")],
    out: Annotated[Path, typer.Option(help="Output folder (must be empty unless --overwrite).")],
    seed: Annotated[int, typer.Option(help="Seed: the same seed gives byte-identical files.")],
    scenes: Annotated[
        int | None, typer.Option(help="Scenes (KITTI frames; SemanticKITTI: sequences).")
    ] = None,
    sequences: Annotated[
        int | None, typer.Option(help="SemanticKITTI sequences (default: --scenes).")
    ] = None,
    scans_per_sequence: Annotated[
        int | None,
        typer.Option(help="Scans per scene at 10 Hz (default 1 KITTI, 10 SemanticKITTI)."),
    ] = None,
    workers: Annotated[int, typer.Option(help="Worker processes (output identical to 1).")] = 1,
    overwrite: Annotated[bool, typer.Option(help="Replace the layout's folders in --out.")] = False,
) -> None:
    """Generate a physically ray-cast synthetic street dataset (see docs/synthetic.md)."""
    from cowin.synth.generate import (
        GenerateJob,
        check_workers,
        generate_dataset,
        prepare_output,
    )

    kitti = format is OutputFormat.kitti
    if kitti and sequences is not None:
        raise CowinError("--sequences applies to --format semantickitti; use --scenes for kitti")
    if sequences is not None and scenes is not None and sequences != scenes:
        raise CowinError(f"--scenes {scenes} and --sequences {sequences} disagree; give one")
    count = scenes if kitti or sequences is None else sequences
    if count is None:
        raise CowinError("give --scenes (or --sequences for semantickitti)")
    scans = scans_per_sequence if scans_per_sequence is not None else (1 if kitti else 10)
    job = GenerateJob(format=format.value, out=out, scenes=count, scans=scans, seed=seed)
    job.check()  # generate_dataset checks again, but the output folder must not be touched first
    check_workers(workers)
    prepare_output(out, job.format, overwrite)
    try:
        written = generate_dataset(job, workers=workers)
    except OSError as err:  # disk full, a file where a layout folder should be, ...
        raise CowinError(f"{err.filename or out}: cannot write: {err.strerror or err}") from None
    except KeyboardInterrupt:  # the workers are already stopped; say what is left behind
        typer.echo(f"error: interrupted; {out} is incomplete (its marker says so)", err=True)
        raise typer.Exit(code=130) from None
    typer.echo(f"wrote {written} scans to {out}")
