"""The trained results of issue 10 (§4): every number of docs/results.md comes from here.

Each subcommand runs the repository's own commands (``cowin evaluate``, ``cowin generate``,
``cowin predict``) as a user would, and writes one JSON file under ``docs/results/`` holding the
command lines, the numbers, the wall time and the machine; ``report`` then writes
``docs/results.md`` from those files alone, so a table never holds a number that no file holds.

    python -m experiments.results train   NAME RUN_DIR          # learning curves + summary
    python -m experiments.results val     NAME CHECKPOINT       # synthetic val: masks, completion
    python -m experiments.results kitti   NAME CHECKPOINT       # synthetic val as KITTI files
    python -m experiments.results real    NAME CHECKPOINT       # genuine KITTI + SemanticKITTI
    python -m experiments.results waymo   NAME CHECKPOINT       # Waymo-layout val (issue 13)
    python -m experiments.results tune    NAME CHECKPOINT       # post-processing, seed-1 scenes
    python -m experiments.results boxfit  NAME CHECKPOINT       # box fits, seed-1 scenes (KITTI AP)
    python -m experiments.results minarea NAME CHECKPOINT       # smallest mask kept, seed-1 scenes
    python -m experiments.results ship    NAME RUN_DIR          # checkpoints/cowin_synthetic.pt
    python -m experiments.results report                        # docs/results.md and its plots

Synthetic val is scenes 0..199 of the reserved validation seed (``SYNTHETIC_VAL_SEED``), which no
training run draws from; the same scenes are written in KITTI's layout by ``cowin generate`` for
the KITTI AP (scene i of the stream is frame i of the folder: both are ``generate_sequence(seed,
i)``). The genuine scans of ``../shared/data/real`` are never used for training or for choosing
a threshold.
"""

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

# report.py names the post-processings
from experiments.report import POSTPROCESS, write_report

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "docs" / "results"
REAL = REPO.parent / "shared" / "data" / "real"
VAL_SCENES = 200
VAL_SEED = 2**32 - 1  # cowin.data.config.SYNTHETIC_VAL_SEED (checked in main)


def post_sets(post: str | dict = "ours") -> tuple[str, ...]:
    """``--set`` options of a post-processing (a name of `POSTPROCESS`, or its settings), for
    `cowin predict` and `cowin evaluate`."""
    settings = POSTPROCESS[post] if isinstance(post, str) else post
    values = {key: json.dumps(v).strip('"') for key, v in settings.items()}  # true, largest
    return tuple(arg for key, v in values.items() for arg in ("--set", f"postprocess.{key}={v}"))


def resolved_post(checkpoint: Path, post: tuple[str, ...]) -> dict:
    """The post-processing a `cowin predict` of ``checkpoint`` with ``post`` runs: the checkpoint's
    config with the ``--set`` options, every knob named (a JSON says which box fit made it)."""
    from dataclasses import asdict

    from cowin import checkpoint as ckpt

    payload = ckpt.load_checkpoint(checkpoint, resumable=False)
    return asdict(ckpt.config_of(payload, checkpoint, list(post[1::2])).postprocess)


def cowin(*args: str) -> str:
    """Run ``cowin ARGS`` (the installed CLI); its stdout, or exit with its error."""
    command = [sys.executable, "-m", "cowin", *args]
    done = subprocess.run(command, capture_output=True, text=True, cwd=REPO)
    if done.returncode != 0:
        sys.exit(f"failed ({done.returncode}): {shlex.join(['cowin', *args])}\n{done.stderr}")
    return done.stdout


def cowin_json(*args: str) -> dict:
    return json.loads(cowin(*args))


def machine() -> dict:
    from cowin.machine import describe

    return describe()


def write(name: str, payload: dict) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(payload, indent=2, sort_keys=False) + "\n")
    print(f"wrote {path.relative_to(REPO)}")
    return path


def line(*args: str) -> str:
    """The command as a user types it in the repository root (paths inside it made relative)."""
    shared = f"{REPO.parent}/shared/"
    return shlex.join(
        ["cowin", *(arg.replace(f"{REPO}/", "").replace(shared, "../shared/") for arg in args)]
    )


# ------------------------------------------------------------------------------------- train
def train(name: str, run_dir: Path, config: str, data: str = "synthetic") -> None:
    """The run's summary, its validation rows and its training loss every 50 steps."""
    rows = [json.loads(text) for text in (run_dir / "metrics.jsonl").read_text().splitlines()]
    summary = json.loads((run_dir / "summary.json").read_text())
    losses = [r for r in rows if r.get("kind") == "train" and r["step"] % 50 == 0]
    write(
        f"train_{name}",
        {
            "run_dir": str(run_dir.relative_to(REPO))
            if run_dir.is_relative_to(REPO)
            else str(run_dir),
            "command": line("train", "--config", config, "--data", data, "--out", str(run_dir)),
            "config_file": config,
            "config": (run_dir / "config.yaml").read_text(),
            "summary": summary,
            "validation": [r for r in rows if r.get("kind") == "val"],
            "train_loss_every_50": [
                {k: r[k] for k in r if k == "step" or k.startswith("loss")} for r in losses
            ],
        },
    )


# --------------------------------------------------------------------------------------- val
def val(name: str, checkpoint: Path, scenes: int, post: tuple[str, ...]) -> None:
    """Mask AP / AP50 / AP70, mIoU and the footprint IoU against visibility on synthetic val."""
    args = (
        "evaluate", "checkpoint", "--checkpoint", str(checkpoint), "--data", "synthetic",
        "--set", f"data.synthetic.val_scenes={scenes}", "--set", "data.val_frames=0",
        *post, "--completion", "--json",
    )  # fmt: skip
    start = time.perf_counter()
    report = cowin_json(*args)
    seconds = time.perf_counter() - start
    write(
        f"val_{name}", {"command": line(*args), "seconds": seconds, "machine": machine(), **report}
    )


# ------------------------------------------------------------------------------------- kitti
def kitti(name: str, checkpoint: Path, scenes: int, work: Path, post: tuple[str, ...]) -> None:
    """KITTI BEV / 3D AP (R40; 0.7 and, loose, 0.5) of result files on synthetic val."""
    root = work / "synthetic-val-kitti"
    generate = ("generate", "--format", "kitti", "--out", str(root), "--seed", str(VAL_SEED),
                "--scenes", str(scenes))  # fmt: skip
    if not (root / "training" / "label_2").is_dir():
        cowin(*generate)
    out = work / f"pred-{name}"
    predict = ("predict", "--checkpoint", str(checkpoint), "--format", "kitti", "--root",
               str(root), "--split", "all", "--out", str(out), *post,
               "--no-progress")  # fmt: skip
    start = time.perf_counter()
    cowin(*predict)
    scores = kitti_scores(root / "training", out / "kitti")
    write(
        f"kitti_{name}",
        {
            "commands": [line(*generate), line(*predict), *scores.pop("commands")],
            "seconds": time.perf_counter() - start,
            "machine": machine(),
            "frames": scenes,
            "postprocess": resolved_post(checkpoint, post),
            **scores,
        },
    )


def kitti_scores(labels: Path, pred_dir: Path) -> dict:
    """``cowin evaluate kitti`` at the official (0.7) and the loose (0.5) Car overlaps."""
    strict = ("evaluate", "kitti", "--gt-root", str(labels), "--pred-dir", str(pred_dir),
              "--classes", "Car", "--allow-missing", "--json")  # fmt: skip
    loose = (*strict, "--loose")
    return {
        "commands": [line(*strict), line(*loose)],
        "overlap_0.7": cowin_json(*strict)["Car"],
        "overlap_0.5": cowin_json(*loose)["Car"],
    }


# -------------------------------------------------------------------------------------- real
def real(name: str, checkpoint: Path, work: Path, post: tuple[str, ...]) -> None:
    """Sim-to-real: genuine KITTI frames (KITTI AP) and SemanticKITTI scans (mask AP50)."""
    start = time.perf_counter()
    scores = real_scores(checkpoint, REAL, work, name, post)
    write(
        f"real_{name}",
        {
            "commands": scores.pop("commands"),
            "seconds": time.perf_counter() - start,
            "machine": machine(),
            "postprocess": resolved_post(checkpoint, post),
            **scores,
        },
    )


def real_scores(checkpoint: Path, root: Path, work: Path, tag: str, post: tuple[str, ...]) -> dict:
    """KITTI AP of ``root/kitti`` and SemanticKITTI mask AP of ``root/semantickitti`` (the
    layout of ``../shared/data/real``), predicted into ``work``; with the command lines."""
    kitti_root, sk_root = root / "kitti", root / "semantickitti"
    out_k, out_s = work / f"real-kitti-{tag}", work / f"real-sk-{tag}"
    predict_k = ("predict", "--checkpoint", str(checkpoint), "--format", "kitti", "--root",
                 str(kitti_root), "--split", "all", "--out", str(out_k), *post,
                 "--no-progress")  # fmt: skip
    predict_s = ("predict", "--checkpoint", str(checkpoint), "--format", "semantickitti",
                 "--root", str(sk_root), "--split", "all", "--out", str(out_s), *post,
                 "--no-progress")  # fmt: skip
    masks = ("evaluate", "masks", "--pred", str(out_s / "frames"), "--gt-format",
             "semantickitti", "--gt-root", str(sk_root), "--split", "all", "--checkpoint",
             str(checkpoint), "--json")  # fmt: skip
    cowin(*predict_k)
    scores = kitti_scores(kitti_root / "training", out_k / "kitti")
    cowin(*predict_s)
    return {
        "commands": [line(*predict_k), *scores.pop("commands"), line(*predict_s), line(*masks)],
        "kitti": scores,
        "semantickitti_masks": cowin_json(*masks),
    }


# ------------------------------------------------------------------------------------- waymo
def waymo(name: str, checkpoint: Path, root: Path, work: Path, post: tuple[str, ...]) -> None:
    """Waymo-layout data (issue 13): the val split scored by `cowin evaluate checkpoint` (masks,
    mAP / mAPH) and, from `cowin predict` files, by `cowin evaluate waymo --by-range`."""
    # every val frame, as `cowin predict` scores them (a checkpoint may carry data.val_frames)
    check = ("evaluate", "checkpoint", "--checkpoint", str(checkpoint), "--data", str(root),
             "--set", "data.val_frames=0", *post, "--json")  # fmt: skip
    out = work / f"waymo-{name}"
    predict = ("predict", "--checkpoint", str(checkpoint), "--format", "waymo", "--root",
               str(root), "--split", "val", "--out", str(out), *post,
               "--no-progress")  # fmt: skip
    score = ("evaluate", "waymo", "--pred", str(out / "frames"), "--gt-format", "waymo",
             "--gt-root", str(root), "--split", "val", "--by-range", "--json")  # fmt: skip
    start = time.perf_counter()
    report = cowin_json(*check)
    cowin(*predict)
    modes = {mode: cowin_json(*score, "--mode", mode) for mode in ("bev", "3d")}
    write(
        f"waymo_{name}",
        {
            "commands": [line(*check), line(*predict), line(*score, "--mode", "bev|3d")],
            "seconds": time.perf_counter() - start,
            "machine": machine(),
            "checkpoint_report": report,
            "by_range": modes,
        },
    )


# -------------------------------------------------------------------------------------- tune
TUNE_SEED, TUNE_SCENES = 1, 60  # neither training (seed 0) nor validation draws these scenes
# `tune`'s readings and `boxfit`'s fits were chosen keeping every mask: the smallest-mask rule
# came later (`minarea`), so their comparisons still keep every mask
EVERY_MASK = {"min_mask_area": 0.0}
TUNE_VARIANTS = {
    "literal (class score, whole mask)": {"mask_score": False, "components": "all"},
    "mask score only": {"mask_score": True, "components": "all"},
    "largest piece only": {"mask_score": False, "components": "largest"},
    "ours (both)": {"mask_score": True, "components": "largest"},
}


def tune_scenes(work: Path) -> tuple[Path, tuple[str, ...]]:
    """The seed-1 scenes in KITTI's layout under ``work`` (written once), and their command."""
    root = work / "tune-seed1"
    generate = ("generate", "--format", "kitti", "--out", str(root), "--seed", str(TUNE_SEED),
                "--scenes", str(TUNE_SCENES))  # fmt: skip
    if not (root / "training" / "label_2").is_dir():
        cowin(*generate)
    return root, generate


def tune(name: str, checkpoint: Path, work: Path) -> None:
    """The post-processing readings compared on scenes of their own (seed 1), where the defaults
    of `cowin.postprocess.detections` were chosen; both halves of the folder's split are scored."""
    root, generate = tune_scenes(work)
    start, rows, commands = time.perf_counter(), {}, [line(*generate)]
    for variant, settings in TUNE_VARIANTS.items():
        sets, rows[variant] = post_sets(settings | EVERY_MASK), {}
        for split in ("train", "val"):
            args = ("evaluate", "checkpoint", "--checkpoint", str(checkpoint), "--data",
                    str(root), "--split", split, *sets, "--json")  # fmt: skip
            rows[variant][split] = cowin_json(*args)["metrics"]
            commands.append(line(*args))
    write(
        f"tune_{name}",
        {
            "commands": commands,
            "seconds": time.perf_counter() - start,
            "machine": machine(),
            "variants": rows,
        },
    )


BOX_FITS = ("hull", "moments", "soft_moments")  # cowin.postprocess.detections.BoxFit


def boxfit(name: str, checkpoint: Path, work: Path) -> None:
    """The box fits of `cowin.postprocess.detections` (``postprocess.box_fit``) compared by KITTI
    BEV / 3D AP on the seed-1 scenes of `tune`, where the default was chosen: the masks are the
    same, only the boxes fitted to them differ."""
    root, generate = tune_scenes(work)
    start, fits, commands = time.perf_counter(), {}, [line(*generate)]
    for fit in BOX_FITS:
        sets = post_sets(POSTPROCESS["ours"] | EVERY_MASK | {"box_fit": fit})
        fits[fit] = tune_kitti(checkpoint, root, work / f"boxfit-{name}-{fit}", sets)
        commands += fits[fit].pop("commands")
    write(
        f"boxfit_{name}",
        {
            "commands": commands,
            "seconds": time.perf_counter() - start,
            "machine": machine(),
            "frames": TUNE_SCENES,
            "fits": fits,
        },
    )


def tune_kitti(checkpoint: Path, root: Path, out: Path, sets: tuple[str, ...]) -> dict:
    """KITTI BEV / 3D AP (`kitti_scores`) of ``checkpoint`` on the tune scenes at ``root`` under
    the ``--set`` options ``sets``, its predictions written under ``out``; with the commands."""
    predict = ("predict", "--checkpoint", str(checkpoint), "--format", "kitti", "--root",
               str(root), "--split", "all", "--out", str(out), *sets, "--no-progress")  # fmt: skip
    cowin(*predict)
    scores = kitti_scores(root / "training", out / "kitti")
    return scores | {"commands": [line(*predict), *scores["commands"]]}


MIN_MASK_AREAS = (0.0, 1.0, 2.0, 3.0, 4.0)  # m2, postprocess.min_mask_area


def minarea(name: str, checkpoint: Path, work: Path) -> None:
    """The smallest kept mask (``postprocess.min_mask_area``) compared on the seed-1 scenes of
    `tune`, where its default was chosen: KITTI BEV / 3D AP over the whole folder and mask AP on
    both halves of its split (``cowin evaluate checkpoint``)."""
    root, generate = tune_scenes(work)
    start, areas, commands = time.perf_counter(), {}, [line(*generate)]
    for area in MIN_MASK_AREAS:
        sets = post_sets(POSTPROCESS["ours"] | {"min_mask_area": area})
        row = tune_kitti(checkpoint, root, work / f"minarea-{name}-{area:g}", sets)
        commands += row.pop("commands")
        for split in ("train", "val"):
            args = ("evaluate", "checkpoint", "--checkpoint", str(checkpoint), "--data",
                    str(root), "--split", split, *sets, "--json")  # fmt: skip
            row[f"masks_{split}"] = cowin_json(*args)["metrics"]
            commands.append(line(*args))
        areas[f"{area:g}"] = row
    write(
        f"minarea_{name}",
        {
            "commands": commands,
            "seconds": time.perf_counter() - start,
            "machine": machine(),
            "frames": TUNE_SCENES,
            "mask_areas": mask_areas(checkpoint),
            "areas": areas,
        },
    )


def mask_areas(checkpoint: Path) -> dict:
    """The areas (m2) of the masks ``checkpoint`` keeps on the seed-1 scenes (its own
    post-processing, every mask kept), split by whether the detection's box matches a vehicle
    (any number of points) at BEV IoU >= 0.5; with how many of each fall under each area of
    `MIN_MASK_AREAS`. In process: the scenes are the tune folder's frames (the same seeds)."""
    import numpy as np

    from cowin.data.synth.sequence import generate_sequence
    from experiments import probe_metrics as pm
    from experiments.sim2real import Probe, synthetic_truth

    probe = Probe(checkpoint, "cpu", post_sets(EVERY_MASK)[1::2])  # the KEY=VALUE of each --set
    cell = probe.predictor.cfg.model.grid.cell_size
    found: dict[str, list[float]] = {"matched": [], "unmatched": []}
    for scene in range(TUNE_SCENES):
        scan = next(generate_sequence(TUNE_SEED, scene, 1))
        gt, _ = synthetic_truth(probe, scan, 1)
        detections, keep = probe.detect(scan.frame.points)
        boxes = detections.boxes[keep][:, [0, 1, 3, 4, 6]].reshape(-1, 5)
        best = pm.ious(boxes, gt).max(axis=1) if len(gt) else np.zeros(len(boxes))
        for mask, iou in zip(detections.masks[keep], best, strict=True):
            found["matched" if iou >= 0.5 else "unmatched"].append(float(mask.sum()) * cell**2)
    return {
        kind: {
            "count": len(areas),
            "percentiles_5_25_50": np.percentile(areas, [5, 25, 50]).tolist() if areas else [],
            "smallest": min(areas, default=None),
            "under": {f"{a:g}": int(np.sum(np.asarray(areas) < a)) for a in MIN_MASK_AREAS[1:]},
        }
        for kind, areas in found.items()
    }


# -------------------------------------------------------------------------------------- ship
def ship(name: str, run_dir: Path) -> None:
    """The run's last checkpoint (end of the schedule, not chosen on val) as the weights-only file
    that ships: `cowin.inference.api.SHIPPED_CHECKPOINT`, with its model card inside."""
    from cowin import checkpoint as ckpt
    from cowin.data.config import SYNTHETIC_VAL_SEED
    from cowin.inference.api import SHIPPED_CHECKPOINT

    payload = ckpt.load_checkpoint(run_dir / "last.pt", resumable=True)
    summary = json.loads((run_dir / "summary.json").read_text())
    cfg = payload["config"]
    cfg["postprocess"].update(POSTPROCESS["ours"])  # what cowin predict runs by default
    card = {
        "model": f"Co-Win, {name}: trained on the synthetic world only (never on real scans)",
        "config": cfg,
        "train_data": f"synthetic world streamed, seed {cfg['data']['synthetic']['seed']}",
        "val_data": f"synthetic scenes of seed {SYNTHETIC_VAL_SEED} (never trained on)",
        "steps": payload["step"],
        "seed": summary["seed"],
        "wall_seconds": summary["seconds"],
        "machine": summary["machine"],
        "results": "docs/results.md; docs/model-card.md",
    }
    ckpt.export_weights(payload, SHIPPED_CHECKPOINT, card)
    size = SHIPPED_CHECKPOINT.stat().st_size / 2**20
    print(f"wrote {SHIPPED_CHECKPOINT.relative_to(REPO)} ({size:.1f} MiB, step {payload['step']})")


# ------------------------------------------------------------------------------------ report
def load(name: str) -> dict | None:
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def main() -> None:
    from cowin.data.config import SYNTHETIC_VAL_SEED

    assert VAL_SEED == SYNTHETIC_VAL_SEED
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="what", required=True)
    for what in ("train", "ship"):
        p = sub.add_parser(what)
        p.add_argument("name"), p.add_argument("run_dir", type=Path)
        if what == "train":
            p.add_argument("--config", required=True, help="the config the run was started with")
            p.add_argument("--data", default="synthetic", help="the run's --data (a folder)")
    for what in ("val", "kitti", "real", "waymo", "tune", "boxfit", "minarea"):
        p = sub.add_parser(what)
        p.add_argument("name"), p.add_argument("checkpoint", type=Path)
        p.add_argument("--work", type=Path, default=REPO / "runs" / "results")
        p.add_argument("--post", choices=sorted(POSTPROCESS), default="ours")
        if what == "waymo":
            p.add_argument("--root", type=Path, default=REPO / "runs" / "waymo-synth")
        else:
            p.add_argument("--scenes", type=int, default=VAL_SCENES)
    sub.add_parser("report")
    args = parser.parse_args()
    post = post_sets(getattr(args, "post", "ours"))
    for key in ("checkpoint", "run_dir", "work", "root"):
        if hasattr(args, key):
            setattr(args, key, getattr(args, key).resolve())
    if args.what == "train":
        train(args.name, args.run_dir, args.config, args.data)
    elif args.what == "ship":
        ship(args.name, args.run_dir)
    elif args.what == "val":
        val(args.name, args.checkpoint, args.scenes, post)
    elif args.what == "kitti":
        kitti(args.name, args.checkpoint, args.scenes, args.work, post)
    elif args.what == "waymo":
        waymo(args.name, args.checkpoint, args.root, args.work, post)
    elif args.what == "real":
        real(args.name, args.checkpoint, args.work, post)
    elif args.what == "tune":
        tune(args.name, args.checkpoint, args.work)
    elif args.what == "boxfit":
        boxfit(args.name, args.checkpoint, args.work)
    elif args.what == "minarea":
        minarea(args.name, args.checkpoint, args.work)
    else:
        write_report(RESULTS, REPO / "docs" / "results.md")


if __name__ == "__main__":
    main()
