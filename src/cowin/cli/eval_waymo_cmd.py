"""``cowin evaluate waymo``: Waymo mAP / mAPH at LEVEL_1 and LEVEL_2 over prediction files.

``--pred`` (e.g. ``cowin predict``'s ``OUT/frames``) and ``--gt`` hold one ``.npz`` per frame in
the format of `cowin.eval.prediction_files`; ``--gt-format F --gt-root R --checkpoint C`` builds
the ground truth from a dataset instead, on the checkpoint's (or ``--config``'s) BEV grid. GT
files should carry ``num_points`` (and ``difficulty``) for the LEVEL rules. Numbers in percent.
"""

import json
from pathlib import Path
from typing import Annotated, Literal

import typer

from cowin.cli._common import user_errors
from cowin.cli._ground_truth import (
    GtCheckpoint,
    GtConfig,
    GtDir,
    GtFormat,
    GtRoot,
    GtSplit,
    paired_frames,
)


def _table(report: dict) -> str:
    lines = [
        f"Waymo {report['mode']} IoU >= {report['iou_threshold']}, {report['frames']} frames",
        f"{'class':<16}{'level':<10}{'mAP':>8}{'mAPH':>8}{'#gt':>8}",
    ]
    for name, levels in report["classes"].items():
        for level, value in levels.items():
            lines.append(
                f"{name:<16}{level:<10}{value['mAP']:>8.2f}{value['mAPH']:>8.2f}"
                f"{value['num_gt']:>8}"
            )
    return "\n".join(lines)


@user_errors
def evaluate_waymo(
    pred: Annotated[Path, typer.Option("--pred", help="Folder of prediction frame files (.npz).")],
    gt: GtDir = None,
    gt_format: GtFormat = None,
    gt_root: GtRoot = None,
    split: GtSplit = "val",
    config: GtConfig = None,
    checkpoint: GtCheckpoint = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print every number as JSON.")] = False,
    mode: Annotated[
        Literal["bev", "3d"], typer.Option("--mode", help="bev: 2D rotated boxes; 3d: 7-DOF.")
    ] = "bev",
    iou: Annotated[float, typer.Option("--iou", help="IoU threshold (vehicles: 0.7).")] = 0.7,
) -> None:
    """Score boxes with the Waymo detection metric (Hungarian matching, heading accuracy)."""
    from cowin.errors import CowinError
    from cowin.eval.prediction_files import require_heights
    from cowin.eval.waymo import waymo_metrics

    if not 0.0 < iou <= 1.0:  # e.g. --iou 70 would silently match nothing
        raise CowinError(f"--iou must lie in (0, 1], got {iou}")
    gt_frames, pred_frames = paired_frames(gt, pred, gt_format, gt_root, split, config, checkpoint)
    if mode == "3d":
        require_heights([*gt_frames, *pred_frames])
    results = waymo_metrics(gt_frames, pred_frames, mode=mode, iou_threshold=iou)
    report = {
        "mode": mode,
        "iou_threshold": iou,
        "frames": len(gt_frames),
        "classes": {
            r.class_name: {
                f"LEVEL_{m.level}": {
                    "mAP": round(100 * m.ap, 4),
                    "mAPH": round(100 * m.aph, 4),
                    "num_gt": m.num_gt,
                }
                for m in (r.level_1, r.level_2)
            }
            for r in results
        },
    }
    typer.echo(json.dumps(report, indent=2) if as_json else _table(report))
