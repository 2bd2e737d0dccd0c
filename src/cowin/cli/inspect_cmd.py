"""``cowin inspect``: what a loader makes of one frame (issue 2, item 8).

Prints the point count and, per instance, class, centre, size, yaw, BEV mask cells and points
inside; ``--json`` prints the same as one JSON object, ``--png`` writes a BEV picture.
"""

import enum
import json
import math
from pathlib import Path
from typing import Annotated

import typer

from cowin.cli._common import user_errors
from cowin.data.frame import Frame
from cowin.errors import CowinError
from cowin.viz.summary import FrameSummary


class DatasetFormat(str, enum.Enum):  # not StrEnum: Python 3.10 is supported
    kitti = "kitti"
    semantickitti = "semantickitti"
    waymo = "waymo"


def load_frame(kind: DatasetFormat, root: Path, frame_id: str, sequence: str | None) -> Frame:
    """The `Frame` of one dataset; loaders are imported here so ``cowin --help`` stays instant."""
    if kind is DatasetFormat.kitti:
        from cowin.data.kitti import load_kitti_frame

        return load_kitti_frame(root, frame_id)
    if kind is DatasetFormat.semantickitti:
        if sequence is None:
            raise CowinError("--sequence is required for --format semantickitti (e.g. 00)")
        from cowin.data.completion_cache import load_completion
        from cowin.data.semantickitti import load_semantickitti_frame
        from cowin.data.semantickitti_io import sequence_dir

        # A first inspect aggregates the whole sequence (minutes for a long one): show a bar.
        labelled = (sequence_dir(root, sequence) / "labels").is_dir()
        aggregation = load_completion(root, sequence, progress=True) if labelled else None
        return load_semantickitti_frame(root, sequence, frame_id, aggregation=aggregation)
    from cowin.data.waymo import load_waymo_frame

    return load_waymo_frame(root, frame_id)


def _text_lines(summary: FrameSummary) -> list[str]:
    lines = [f"points: {summary.points}", f"instances: {len(summary.instances)}"]
    for i, inst in enumerate(summary.instances):
        centre = ", ".join(f"{v:.2f}" for v in inst.center)
        size = ", ".join(f"{v:.2f}" for v in inst.size)
        lines.append(
            f"  [{i}] {inst.class_name:<12} centre ({centre})  size ({size})  yaw {inst.yaw:+.3f}"
            f"  mask_cells {inst.mask_cells}  points {inst.num_points}"
        )
    return lines


@user_errors
def inspect(
    format: Annotated[DatasetFormat, typer.Option("--format", help="Dataset format.")],
    root: Annotated[Path, typer.Option(help="Dataset root (KITTI: the folder with training/).")],
    frame: Annotated[str, typer.Option(help="Frame id, e.g. 000008.")],
    sequence: Annotated[str | None, typer.Option(help="SemanticKITTI sequence, e.g. 00.")] = None,
    json_output: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    png: Annotated[Path | None, typer.Option(help="Write a BEV picture to this PNG file.")] = None,
    cell_size: Annotated[
        float, typer.Option(min=0.01, help="BEV cell size (m) for the mask-cell counts.")
    ] = 0.2,
) -> None:
    """Show what the loader reads from one frame: points, boxes, mask cells, points per box."""
    from cowin.viz.bev import DATASET_ROIS, render_bev
    from cowin.viz.summary import summarize_frame

    if not math.isfinite(cell_size):
        raise CowinError(f"--cell-size must be a finite number of metres, got {cell_size}")
    loaded = load_frame(format, root, frame, sequence)
    summary = summarize_frame(loaded, cell_size)
    if png is not None:
        try:
            png.parent.mkdir(parents=True, exist_ok=True)
            render_bev(loaded, png, roi=DATASET_ROIS[format.value])
        except OSError as err:
            raise CowinError(f"{png}: cannot write the picture ({err.strerror or err})") from None
        typer.echo(f"wrote {png}", err=True)  # stderr: --json keeps stdout one object
    if json_output:
        typer.echo(json.dumps(summary.to_json()))
    else:
        typer.echo("\n".join(_text_lines(summary)))
