"""docs/results.md from the JSON files of ``experiments/results.py`` (and nothing else).

Every number in the page is read from a file in ``docs/results/``; a row whose file does not exist
says "not run". The plots (learning curves, footprint IoU against visibility) are drawn from the
same files.
"""

import json
import math
import re
from pathlib import Path

# (JSON name, the row's label, its config) in the order of the paper's Table 4 (§4.4)
MODELS = (
    ("baseline", "PointPillars + ResNet-50 (baseline)", "configs/results/baseline_cpu.yaml"),
    ("afn", "+ AFN", "configs/results/afn_cpu.yaml"),
    ("spcn", "+ AFN + SPCN", "configs/results/spcn_cpu.yaml"),
    ("ggit", "+ AFN + SPCN + GGIT (encoder, backbone)", "configs/results/ggit_cpu.yaml"),
    ("cowin", "Co-Win (full)", "configs/kitti_cpu.yaml"),
    (
        "masked_attention",
        "Co-Win, masked attention on",
        "configs/results/masked_attention_cpu.yaml",
    ),
    (
        "no_cpe",
        "Co-Win, window position term off (literal paper)",
        "configs/results/no_cpe_cpu.yaml",
    ),
    ("baseline_seed1", "baseline, seed 1", "configs/results/baseline_seed1_cpu.yaml"),
    ("cowin_seed1", "Co-Win (full), seed 1", "configs/results/cowin_seed1_cpu.yaml"),
    ("long", "Co-Win (full), 3x schedule (5,400 steps)", "configs/results/cowin_long_cpu.yaml"),
    (
        "long_seed1",
        "Co-Win (full), 3x schedule (5,400 steps), seed 1",
        "configs/results/cowin_long_seed1_cpu.yaml",
    ),
    (
        "baseline_long",
        "PointPillars + ResNet-50 (baseline), 3x schedule (5,400 steps)",
        "configs/results/baseline_long_cpu.yaml",
    ),
    (
        "sim2real",
        "Co-Win (full), sim-to-real augmentation",
        "configs/results/sim2real_cpu.yaml",
    ),
    ("realtime", "Co-Win real-time (0.5 m cells, issue 11)", "configs/kitti_realtime.yaml"),
    (
        "realtime_long",
        "Co-Win real-time (0.5 m cells), 3x schedule (5,400 steps)",
        "configs/results/realtime_long_cpu.yaml",
    ),
    # issue 26: the new synthetic world. "world" trained on it; "long_newval" is the long row's
    # checkpoint (trained on the world before it) scored on the new world's val scenes
    ("world", "Co-Win (full), new world, 5,400 steps", "configs/results/cowin_world_cpu.yaml"),
    (
        "baseline_world",
        "PointPillars + ResNet-50 (baseline), new world, 5,400 steps",
        "configs/results/baseline_world_cpu.yaml",
    ),
    (
        "world_2h",
        "Co-Win (full), new world, 8,000 steps, lr 1e-3 (issue 27's 2-hour row)",
        "configs/results/cowin_world_2h_cpu.yaml",
    ),
    (
        "world_2h_lr2e-3",
        "Co-Win (full), new world, 7,200 steps, lr 2e-3, 1 thread + 1 loader worker",
        "configs/results/cowin_world_2h_lr2e-3_cpu.yaml",
    ),
    (
        "long_newval",
        "Co-Win (full), 5,400 steps on the old world, scored on the new",
        "configs/results/cowin_long_cpu.yaml",
    ),
    # the same checkpoints as baseline / cowin, post-processed by the paper's §3.5 alone
    ("baseline_literal", "baseline, literal post-processing", "configs/results/baseline_cpu.yaml"),
    ("cowin_literal", "Co-Win (full), literal post-processing", "configs/kitti_cpu.yaml"),
)
LABELS = {name: label for name, label, _ in MODELS}
CONFIGS = {name: config for name, _, config in MODELS}
COLOURS = {name: f"C{k}" for k, (name, _, _) in enumerate(MODELS)}  # one colour per row, every plot


def _load(folder: Path, name: str) -> dict | None:
    path = folder / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _num(value: float | None, digits: int = 1) -> str:
    return (
        "n/a"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else (f"{value:.{digits}f}")
    )


def _minus(first: float | None, second: float | None) -> float | None:
    """``first - second``, or None where either is missing (a row not run)."""
    return None if first is None or second is None else first - second


def _machine(info: dict) -> str:
    bf16 = ", ".join(info.get("cpu_bf16") or []) or "no native bf16"
    return f"{info['cpu']} ({bf16}), torch {info['torch']}, {info['threads']} thread(s)"


ALL = tuple(name for name, _, _ in MODELS)
SHIPPED = "world_2h"  # the row whose weights are checkpoints/cowin_synthetic.pt (its model card)
# Rows trained or scored on the new synthetic world (issue 26); every other row is the old world's.
NEW_WORLD = ("world", "baseline_world", "world_2h", "world_2h_lr2e-3", "long_newval")


# The post-processing of every row, spelled out because a checkpoint carries the postprocess
# section it was trained with: "ours" = the defaults of cowin.postprocess.detections (Mask2Former's
# instance score, the heaviest connected piece of each mask, no mask under 3 m2), "literal" = the
# paper's §3.5 alone. experiments/results.py passes them to the cowin commands.
POSTPROCESS = {
    "ours": {"mask_score": True, "components": "largest", "min_mask_area": 3.0},
    "literal": {"mask_score": False, "components": "all", "min_mask_area": 0.0},
}


def periodic_post(run: dict) -> str:
    """The name in `POSTPROCESS` of a run's post-processing during training, read from its config:
    runs made before the defaults became ours used the literal §3.5 (a config of that time has no
    ``components`` key: every piece was kept)."""
    import yaml

    post = yaml.safe_load(run.get("config") or "{}").get("postprocess") or {}
    found = {
        "mask_score": bool(post.get("mask_score")),
        "components": post.get("components", "all"),
    }
    # training-time validation predates min_mask_area: the two knobs of that time name it
    names = [name for name, settings in POSTPROCESS.items()
             if {key: settings[key] for key in found} == found]  # fmt: skip
    return names[0] if names else f"mask_score {found['mask_score']}, {found['components']}"


def training_table(folder: Path, models: tuple[str, ...] = ALL) -> list[str]:
    lines = [
        "| row | config | steps | batch | seed | wall time | machine | best val mask AP50 (step) "
        "| its post-processing |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, label, _ in MODELS:
        run = _load(folder, f"train_{name}") if name in models else None
        if run is None:
            continue
        s = run["summary"]
        batch = next(
            (ln.split(":")[1].strip() for ln in run["config"].splitlines()
             if ln.strip().startswith("batch_size:")), "?"
        )  # fmt: skip
        lines.append(
            f"| {label} | `{run['config_file']}` | {s['step']} | {batch} | {s['seed']} "
            f"| {s['seconds'] / 60:.0f} min | {_machine(s['machine'])} "
            f"| {_num(s['best_value'])} ({s['best_step']}) | {periodic_post(run)} |"
        )
    return lines


def val_table(folder: Path, models: tuple[str, ...] = ALL) -> list[str]:
    lines = [
        "| row | smallest mask | mask AP | mask AP50 | mask AP70 | mIoU | vehicle IoU | GT "
        "| predictions | JSON |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, label, _ in MODELS:
        if name not in models:
            continue
        result = _load(folder, f"val_{name}")
        if result is None:
            lines.append(f"| {label} | | not run | | | | | | | |")
            continue
        m = result["metrics"]
        lines.append(
            f"| {label} | {smallest_mask(result)} | {_num(m['mask_ap'])} | {_num(m['mask_ap50'])} "
            f"| {_num(m['mask_ap70'])} "
            f"| {_num(m['miou'])} | {_num(m['iou_vehicle'])} | {m['num_gt']:.0f} "
            f"| {m['num_pred']:.0f} | `docs/results/val_{name}.json` |"
        )
    return lines


SEED_PAIRS = (("baseline", "baseline_seed1"), ("cowin", "cowin_seed1"), ("long", "long_seed1"))
SPREAD_METRICS = (
    ("mask AP", "mask_ap", 1),
    ("mask AP50", "mask_ap50", 1),
    ("mask AP70", "mask_ap70", 1),
    ("mIoU", "miou", 1),
    ("footprint IoU, >= 30 % visible", None, 3),
)


def _val_value(result: dict | None, key: str | None) -> float | None:
    """A metric of a ``val_NAME.json`` (``key`` None: the mean footprint IoU, >= 30 % visible)."""
    if result is None:
        return None
    if key is None:
        done = result.get("completion")
        return None if done is None else done["mean_iou_visible_30"]
    return result["metrics"][key]


def seed_table(folder: Path) -> list[str]:
    """The run-to-run spread: seed 0 and seed 1 of the baseline and of Co-Win, same schedule."""
    lines = [
        "| row | metric | seed 0 | seed 1 | seed 1 - seed 0 |",
        "|---|---|---|---|---|",
    ]
    for first, second in SEED_PAIRS:
        runs = _load(folder, f"val_{first}"), _load(folder, f"val_{second}")
        for title, key, digits in SPREAD_METRICS:
            a, b = (_val_value(run, key) for run in runs)
            gap = _minus(b, a)
            lines.append(
                f"| {LABELS[first]} | {title} | {_num(a, digits)} "
                f"| {_num(b, digits) if b is not None else 'not run'} | {_num(gap, digits)} |"
            )
    return lines


def box_fit(result: dict) -> str:
    """The box fit of a KITTI-format result JSON: files written before ``postprocess.box_fit``
    existed name no post-processing, and were all fitted by the hull's least rectangle."""
    return result.get("postprocess", {}).get("box_fit", "hull")


def smallest_mask(result: dict) -> str:
    """The smallest kept mask of a result JSON: from its ``postprocess`` record, else from the
    ``--set`` of its command; files written before ``postprocess.min_mask_area`` kept every mask."""
    area = result.get("postprocess", {}).get("min_mask_area")
    if area is None:
        commands = result.get("commands") or [result.get("command", "")]
        found = re.findall(r"postprocess\.min_mask_area=([0-9.]+)", " ".join(commands))
        area = float(found[-1]) if found else 0.0
    return area_label(area)


def area_label(area: float) -> str:
    """A smallest kept mask as the tables write it."""
    return "every mask" if area == 0 else f"{area:g} m2"


def kitti_table(folder: Path, prefix: str, models: tuple[str, ...]) -> list[str]:
    lines = [
        "| row | box fit | smallest mask | overlap | BEV easy | BEV moderate | BEV hard | 3D easy "
        "| 3D moderate | 3D hard |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in models:
        result = _load(folder, f"{prefix}_{name}")
        if result is None:
            lines.append(f"| {LABELS[name]} | | | not run | | | | | | |")
            continue
        scores = result["kitti"] if prefix == "real" else result
        fit = f"{box_fit(result)} | {smallest_mask(result)}"
        for overlap in ("0.7", "0.5"):
            car = scores[f"overlap_{overlap}"]
            cells = " | ".join(_num(v, 2) for metric in ("bev", "3d") for v in car[metric]["R40"])
            lines.append(f"| {LABELS[name]} | {fit} | {overlap} | {cells} |")
    return lines


BOX_FIT_LABELS = {
    "hull": "least rectangle of the cells' hull (before)",
    "moments": "cells' second moments",
    "soft_moments": "second moments, cells weighted by mask probability (default)",
}


def boxfit_table(folder: Path, name: str = "world_2h") -> list[str]:
    """KITTI BEV / 3D AP (R40, moderate) of each box fit on the seed-1 scenes where the default was
    chosen, from ``docs/results/boxfit_NAME.json``."""
    result = _load(folder, f"boxfit_{name}")
    if result is None:
        return ["not run"]
    lines = [
        "| box fit | BEV 0.7 | BEV 0.5 | 3D 0.7 | 3D 0.5 |",
        "|---|---|---|---|---|",
    ]
    for fit, scores in result["fits"].items():
        cells = [_num(scores[f"overlap_{o}"][m]["R40"][1], 2) for m in ("bev", "3d")
                 for o in ("0.7", "0.5")]  # fmt: skip
        lines.append(f"| {BOX_FIT_LABELS.get(fit, fit)} | " + " | ".join(cells) + " |")
    return lines


def minarea_table(folder: Path, name: str = "world_2h") -> list[str]:
    """KITTI BEV / 3D AP (R40, moderate) and mask AP50 of each smallest kept mask on the seed-1
    scenes where the default was chosen, from ``docs/results/minarea_NAME.json``."""
    result = _load(folder, f"minarea_{name}")
    if result is None:
        return ["not run"]
    lines = [
        "| smallest mask kept | BEV 0.7 | BEV 0.5 | 3D 0.7 | mask AP50, train half | mask AP50, "
        "val half | mask AP, val half |",
        "|---|---|---|---|---|---|---|",
    ]
    for area, row in result["areas"].items():
        kitti = [_num(row[f"overlap_{o}"][m]["R40"][1], 2) for m, o in
                 (("bev", "0.7"), ("bev", "0.5"), ("3d", "0.7"))]  # fmt: skip
        masks = [_num(row["masks_train"]["mask_ap50"], 1), _num(row["masks_val"]["mask_ap50"], 1),
                 _num(row["masks_val"]["mask_ap"], 1)]  # fmt: skip
        lines.append(f"| {area_label(float(area))} | " + " | ".join(kitti + masks) + " |")
    return lines


def completion_table(folder: Path, models: tuple[str, ...]) -> list[str]:
    found = {name: _load(folder, f"val_{name}") for name in models}
    found = {name: r["completion"] for name, r in found.items() if r and "completion" in r}
    if not found:
        return ["not run"]
    header = "| visible fraction | " + " | ".join(
        f"{LABELS[n]}: vehicles | mean IoU | IoU >= 0.8" for n in found
    )
    lines = [header + " |", "|---" * (1 + 3 * len(found)) + "|"]
    first = next(iter(found.values()))
    for b, edge in enumerate(first["bins"]):
        cells = []
        for done in found.values():
            row = done["bins"][b]
            cells += [str(row["count"]), _num(row["mean_iou"], 3), _num(100 * row["share_iou_80"])
                      + "%" if row["count"] else "n/a"]  # fmt: skip
        lines.append(f"| {edge['low']:.0%}-{edge['high']:.0%} | " + " | ".join(cells) + " |")
    summary = [
        "| **>= 30 % visible** | " + " | ".join(
            f"{done['vehicles']} known | {_num(done['mean_iou_visible_30'], 3)} "
            f"| {_num(100 * done['share_iou_80_visible_30'])}%"
            for done in found.values()
        ) + " |"
    ]  # fmt: skip
    return lines + summary


def real_masks_table(folder: Path, models: tuple[str, ...]) -> list[str]:
    lines = [
        "| row | scans | GT | predictions | mask AP50 | mask AP | vehicle IoU |",
        "|---" * 7 + "|",
    ]
    for name in models:
        result = _load(folder, f"real_{name}")
        if result is None:
            lines.append(f"| {LABELS[name]} | not run | | | | | |")
            continue
        m = result["semantickitti_masks"]
        o = m["overall"]
        lines.append(
            f"| {LABELS[name]} | {m['frames']} | {o['num_gt']} | {o['num_pred']} "
            f"| {_num(o['AP50'])} | {_num(o['AP'])} "  # cowin evaluate masks prints percent
            f"| {_num(m['miou']['iou_vehicle'])} |"
        )
    return lines


PROBES = {
    "original": "the scans as they are",
    "intensity_zero": "every intensity 0",
    "intensity_matched": "intensities quantile-mapped onto synthetic val's",
    "z_up": "every point 0.1 m higher",
    "z_down": "every point 0.1 m lower",
    "half_density": "every other point dropped",
}


def sim2real_table(folder: Path, models: tuple[str, ...]) -> list[str]:
    """The probes of experiments/sim2real.py: genuine scans rewritten one way, then scored."""
    lines = [
        "| probe | row | KITTI BEV moderate 0.7 | KITTI BEV moderate 0.5 | SemanticKITTI mask AP50 "
        "| predictions | vehicle IoU |",
        "|---" * 7 + "|",
    ]
    found = {name: _load(folder, f"sim2real_{name}") for name in models}
    if not any(found.values()):
        return ["not run"]
    for probe, what in PROBES.items():
        for name, result in found.items():
            row = None if result is None else result["probes"].get(probe)
            if row is None:
                lines.append(f"| {probe} ({what}) | {LABELS[name]} | not run | | | | |")
                continue
            h = row["headline"]
            lines.append(
                f"| {probe} ({what}) | {LABELS[name]} "
                f"| {_num(h['kitti_bev_r40_moderate_0.7'], 2)} "
                f"| {_num(h['kitti_bev_r40_moderate_0.5'], 2)} "
                f"| {_num(h['semantickitti_mask_ap50'])} | {h['semantickitti_predictions']} "
                f"| {_num(h['semantickitti_iou_vehicle'])} |"
            )
    return lines


def tune_table(folder: Path, name: str = "cowin") -> list[str]:
    """Post-processing readings on the seed-1 scenes where the defaults were chosen."""
    result = _load(folder, f"tune_{name}")
    if result is None:
        return ["not run"]
    lines = [
        "| post-processing | mask AP50, scenes 0-29 | mask AP50, 30-59 | mask AP70, 0-29 "
        "| mask AP70, 30-59 | mIoU, 0-29 | mIoU, 30-59 |",
        "|---" * 7 + "|",
    ]
    for variant, halves in result["variants"].items():
        cells = [_num(halves[h][key]) for key in ("mask_ap50", "mask_ap70", "miou")
                 for h in ("train", "val")]  # fmt: skip
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    return lines


FINETUNE_CHANGES = (  # what the sentence under the fine-tuning table compares
    ("KITTI mask AP50", lambda r: r["kitti_masks"]["AP50"], 1),
    ("KITTI BEV AP at 0.5", lambda r: r["kitti"]["overlap_0.5"]["bev"]["R40"][1], 2),
    ("the training scans' mask AP50", lambda r: r["training_scans_masks"]["mask_ap50"], 1),
)


def _change(old: float, new: float, digits: int) -> str:
    trend = "up" if new > old else "down" if new < old else "the same"
    return f"{_num(old, digits)} -> {_num(new, digits)} ({trend})"


def finetune_table(folder: Path, name: str = "finetune_custom") -> list[str]:
    """Issue 29's fine-tuning run: the shipped model before and after, on the genuine frames."""
    result = _load(folder, name)
    if result is None:
        return ["not run"]
    lines = [
        "| model | KITTI BEV AP R40 moderate 0.7 / 0.5 | KITTI 3D AP R40 moderate 0.7 / 0.5 "
        "| KITTI mask AP50 (in view) | predictions on the 7 frames "
        "| the 3 training scans' mask AP50 (fitted, not held out) |",
        "|---" * 6 + "|",
    ]
    steps = result["steps"]
    for key, label in (("before", "shipped (before)"), ("after", f"fine-tuned {steps} steps")):
        row = result[key]
        bev, box = (
            " / ".join(
                _num(row["kitti"][f"overlap_{o}"][kind]["R40"][1], 2) for o in ("0.7", "0.5")
            )
            for kind in ("bev", "3d")
        )
        masks, fitted = row["kitti_masks"], row["training_scans_masks"]["mask_ap50"]
        lines.append(
            f"| {label} | {bev} | {box} | {_num(masks['AP50'])} | {masks['num_pred']} "
            f"| {_num(fitted)} |"
        )
    changes = "; ".join(
        f"{what} {_change(value(result['before']), value(result['after']), digits)}"
        for what, value, digits in FINETUNE_CHANGES
    )
    skipped = result["train"]["summary"]["skipped_steps"]
    return [
        *lines,
        "",
        f"After fine-tuning: {changes}.",
        "",
        f"Seed {result['seed']}, {steps} steps of batch 1 in {result['train_seconds'] / 60:.1f} "
        f"min ({result['wall_seconds'] / 60:.1f} min with the conversion and both scorings) on "
        f"{_machine(result['machine'])}; {skipped} skipped steps.",
    ]


def waymo_table(folder: Path, name: str = "cowin", train: str = "waymo") -> list[str]:
    """Vehicle mAP / mAPH (percent, IoU 0.7) on Waymo-layout val, overall and per RANGE band,
    from ``waymo_NAME.json``, with the mask metrics and the run of ``train_TRAIN.json``."""
    result = _load(folder, f"waymo_{name}")
    if result is None:
        return ["not run"]
    run = _load(folder, f"train_{train}")
    trained = [] if run is None else [
        f"Trained {run['summary']['step']} steps, seed {run['summary']['seed']}, in "
        f"{run['summary']['seconds'] / 60:.0f} min on {_machine(run['summary']['machine'])} "
        f"(`docs/results/train_{train}.json`).",
        "",
    ]  # fmt: skip
    if "checkpoint_report" in result:  # the mask metrics of the same frames
        report = result["checkpoint_report"]
        m = report["metrics"]
        trained += [
            f"Masks on the same {report['frames']} val frames (`cowin evaluate checkpoint`): mask "
            f"AP50 {_num(m['mask_ap50'])}, AP70 {_num(m['mask_ap70'])}, mIoU {_num(m['miou'])}, "
            f"{m['num_gt']:.0f} vehicles, {m['num_pred']:.0f} predictions "
            f"(`docs/results/waymo_{name}.json`).",
            "",
        ]
    lines = [
        *trained,
        "| mode | range | LEVEL_1 mAP | LEVEL_1 mAPH | LEVEL_1 GT | LEVEL_2 mAP | LEVEL_2 mAPH "
        "| LEVEL_2 GT |",
        "|---" * 8 + "|",
    ]
    for mode, scores in result["by_range"].items():
        rows = {"all": scores["classes"]["vehicle"], **scores["ranges"]["vehicle"]}
        for band, levels in rows.items():
            one, two = levels["LEVEL_1"], levels["LEVEL_2"]
            lines.append(
                f"| {mode} | {band} | {_num(one['mAP'], 2)} | {_num(one['mAPH'], 2)} "
                f"| {one['num_gt']} | {_num(two['mAP'], 2)} | {_num(two['mAPH'], 2)} "
                f"| {two['num_gt']} |"
            )
    return lines


def _metric(folder: Path, name: str, key: str | None) -> float | None:
    return _val_value(_load(folder, f"val_{name}"), key)


LONG = ("long", "baseline_long")  # the 5,400-step rows: Co-Win and the baseline


def verdict(value: float | None, goal: float) -> str:
    """A target's verdict: ``value >= goal``, or "not measured" when a run is missing."""
    return "not measured" if value is None else ("met" if value >= goal else "missed")


def targets_table(folder: Path, longer: str = LONG[0], longer_baseline: str = LONG[1]) -> list[str]:
    """Issue 10's targets, each checked against the JSON files: for the main model and for the
    same model on the longer schedule (``val_LONGER.json``), whose AP70 margin is taken over the
    baseline on that same schedule (``val_LONGER_BASELINE.json``)."""
    # the seed-1 repeats: Co-Win's on each schedule, over the baseline's seed 1 at 1,800 steps and
    # over the one baseline run at 5,400
    repeats = ("cowin_seed1", "baseline_seed1", f"{longer}_seed1")
    rows = ("cowin", "baseline", longer, longer_baseline, *repeats)
    ap70 = {name: _metric(folder, name, "mask_ap70") for name in rows}

    def margin(cowin: str, baseline: str) -> float | None:
        return _minus(ap70[cowin], ap70[baseline])

    def long_verdict(value: float | None, missing: str) -> str:
        return f"not measured (no {missing} at 5,400 steps)" if value is None else verdict(value, 5)

    ap50, completion = _metric(folder, "cowin", "mask_ap50"), _metric(folder, "cowin", None)
    short_margin, long_margin = margin("cowin", "baseline"), margin(longer, longer_baseline)
    seed1_margin = margin("cowin_seed1", "baseline_seed1")
    long_seed1_margin = margin(f"{longer}_seed1", longer_baseline)
    long_ap50, long_done = _metric(folder, longer, "mask_ap50"), _metric(folder, longer, None)
    missing = "baseline" if ap70[longer] is not None else "Co-Win run"
    return [
        "| target | Co-Win, 1,800 steps | verdict | Co-Win, 5,400 steps | verdict |",
        "|---|---|---|---|---|",
        f"| Co-Win mask AP50 >= 85 | {_num(ap50)} | {verdict(ap50, 85.0)} "
        f"| {_num(long_ap50)} | {verdict(long_ap50, 85.0)} |",
        f"| Co-Win mask AP70 >= baseline + 5 (same schedule) | {_num(short_margin)} "
        f"| {verdict(short_margin, 5.0)} | {_num(long_margin)} "
        f"| {long_verdict(long_margin, missing)} |",
        f"| the same, Co-Win's seed 1 (baseline: seed 1; one seed at 5,400 steps) "
        f"| {_num(seed1_margin)} | {verdict(seed1_margin, 5.0)} | {_num(long_seed1_margin)} "
        f"| {verdict(long_seed1_margin, 5.0)} |",
        f"| mean footprint IoU >= 0.8 for vehicles >= 30 % visible | {_num(completion, 3)} "
        f"| {verdict(completion, 0.8)} | {_num(long_done, 3)} | {verdict(long_done, 0.8)} |",
    ]


# three models, each on 1,800 and 5,400 steps with one seed and lr schedule shape; and Co-Win's
# 5,400 steps again with seed 1
SCHEDULES = (
    "baseline", "baseline_long", "cowin", "long", "long_seed1", "realtime", "realtime_long",
)  # fmt: skip
# (schedule, main model, real-time model): issue 11 item 4 compares them on one schedule
REALTIME_PAIRS = (("1,800", "cowin", "realtime"), ("5,400", "long", "realtime_long"))


def realtime_table(folder: Path, pairs: tuple[tuple[str, ...], ...] = REALTIME_PAIRS) -> list[str]:
    """Issue 11's accuracy target for the real-time config: its mask AP50 within 3 points of the
    main model's, each pair trained on one schedule and scored on the same 200 val scans."""
    lines = [
        "| schedule | main model mask AP50 | real-time mask AP50 | real-time - main "
        "| target: within 3 | main mask AP70 | real-time mask AP70 "
        "| main footprint IoU >= 30 % | real-time footprint IoU >= 30 % |",
        "|---" * 9 + "|",
    ]
    for steps, main, fast in pairs:
        results = [_load(folder, f"val_{n}") for n in (main, fast)]  # each file read once
        (main50, fast50), (main70, fast70), (main_done, fast_done) = (
            [_val_value(result, key) for result in results]
            for key in ("mask_ap50", "mask_ap70", None)
        )
        gap = _minus(fast50, main50)
        lines.append(
            f"| {steps} steps | {_num(main50)} | {_num(fast50)} | {_num(gap)} "
            f"| {verdict(gap, -3.0)} | {_num(main70)} | {_num(fast70)} "
            f"| {_num(main_done, 3)} | {_num(fast_done, 3)} |"
        )
    return lines


def _kitti_bev(folder: Path, name: str, overlap: str) -> float | None:
    """A row's KITTI BEV AP (R40, moderate) on synthetic val at an overlap, from kitti_NAME.json."""
    result = _load(folder, f"kitti_{name}")
    return None if result is None else result[f"overlap_{overlap}"]["bev"]["R40"][1]


def _real_ap50(folder: Path, name: str) -> float | None:
    """A row's mask AP50 on the genuine SemanticKITTI scans, from real_NAME.json."""
    result = _load(folder, f"real_{name}")
    return None if result is None else result["semantickitti_masks"]["overall"]["AP50"]


def kitti_and_real_cells(folder: Path, name: str) -> tuple[str, str]:
    """A row's KITTI BEV AP (R40, moderate) at 0.7 / 0.5 on synthetic val and its genuine
    SemanticKITTI mask AP50, as table cells ("n/a" where the file does not exist)."""
    bevs = [_kitti_bev(folder, name, overlap) for overlap in ("0.7", "0.5")]
    bev = "n/a" if None in bevs else " / ".join(_num(value, 2) for value in bevs)
    return bev, _num(_real_ap50(folder, name))


def schedule_table(folder: Path, models: tuple[str, ...] = SCHEDULES) -> list[str]:
    """Each model on two schedule lengths: the final scores on synthetic val (200 scans), as
    KITTI result files, and on the genuine SemanticKITTI scans, with each run's periodic val."""
    lines = [
        "| row | steps | wall time | mask AP50 | mask AP70 | mask AP | footprint IoU >= 30 % "
        "| KITTI BEV moderate 0.7 / 0.5 | genuine SemanticKITTI mask AP50 "
        "| periodic val AP50 (50 scenes) by step |",
        "|---" * 10 + "|",
    ]
    for name in models:
        run, result = _load(folder, f"train_{name}"), _load(folder, f"val_{name}")
        if run is None or result is None:
            lines.append(f"| {LABELS[name]} | not run |" + " |" * 8)
            continue
        m, done = result["metrics"], _val_value(result, None)
        bev, sk = kitti_and_real_cells(folder, name)
        curve = ", ".join(f"{r['step']}: {_num(r['mask_ap50'])}" for r in run["validation"])
        curve += f" ({periodic_post(run)} post-processing)"
        summary = run["summary"]
        lines.append(
            f"| {LABELS[name]} | {summary['step']} | {summary['seconds'] / 60:.0f} min "
            f"| {_num(m['mask_ap50'])} | {_num(m['mask_ap70'])} | {_num(m['mask_ap'])} "
            f"| {_num(done, 3)} | {bev} | {sk} | {curve} |"
        )
    return lines


# The summary table at the top of the page: rows that have run, in this order.
SUMMARY_ROWS = (
    "baseline", "baseline_seed1", "afn", "spcn", "ggit", "cowin", "cowin_seed1",
    "masked_attention", "no_cpe", "sim2real", "long", "long_seed1", "baseline_long",
    "long_newval", "world", "baseline_world", "world_2h", "world_2h_lr2e-3",
)  # fmt: skip


def summary_table(folder: Path, models: tuple[str, ...] = SUMMARY_ROWS) -> list[str]:
    """Every scored row's headline metrics on synthetic val, KITTI result files and the genuine
    SemanticKITTI scans; a row without its val file is left out."""
    lines = [
        "| row | val world | mask AP | mask AP50 | mask AP70 | mIoU "
        "| KITTI BEV AP R40 moderate, 0.7 / 0.5 | footprint IoU, vehicles >= 30 % visible "
        "| genuine SemanticKITTI mask AP50 |",
        "|---" * 9 + "|",
    ]
    for name in models:
        result = _load(folder, f"val_{name}")
        if result is None:
            continue
        m = result["metrics"]
        bev, sk = kitti_and_real_cells(folder, name)
        label = LABELS[name] + (" (`checkpoints/cowin_synthetic.pt`)" if name == SHIPPED else "")
        world = "new" if name in NEW_WORLD else "old"
        lines.append(
            f"| {label} | {world} | {_num(m['mask_ap'])} | {_num(m['mask_ap50'])} "
            f"| {_num(m['mask_ap70'])} | {_num(m['miou'])} | {bev} "
            f"| {_num(_val_value(result, None), 3)} | {sk} |"
        )
    return lines


WORLD_PAIR = ("world", "baseline_world")  # Co-Win and the baseline, one recipe, the new world
WORLD_ROWS = (*WORLD_PAIR, "world_2h", "world_2h_lr2e-3")  # ... and issue 27's 2-hour rows


def margin_table(folder: Path, first: str, second: str) -> list[str]:
    """Two rows side by side and their difference, on every score the page has for both; the last
    line is issue 10's margin target (mask AP70 at least 5 points over the baseline)."""
    val = {name: _load(folder, f"val_{name}") for name in (first, second)}
    scores = [(title, lambda n, k=key: _val_value(val[n], k), digits)
              for title, key, digits in SPREAD_METRICS]  # fmt: skip
    scores += [
        ("KITTI BEV AP R40 moderate, 0.7", lambda n: _kitti_bev(folder, n, "0.7"), 2),
        ("KITTI BEV AP R40 moderate, 0.5", lambda n: _kitti_bev(folder, n, "0.5"), 2),
        ("genuine SemanticKITTI mask AP50", lambda n: _real_ap50(folder, n), 1),
    ]
    lines = [
        f"| score | {LABELS[first]} | {LABELS[second]} | difference |",
        "|---|---|---|---|",
    ]
    for title, value, digits in scores:
        a, b = value(first), value(second)
        gap = _minus(a, b)
        lines.append(f"| {title} | {_num(a, digits)} | {_num(b, digits)} | {_num(gap, digits)} |")
    gap70 = _minus(*(_val_value(val[n], "mask_ap70") for n in (first, second)))
    lines.append(f"| target: mask AP70 difference >= 5 | | | {verdict(gap70, 5.0)} |")
    return lines


# Issue 26's "done when", each read from the probe JSON of experiments/sim2real.py:
# (what, probe, key, goal, "min" = at least the goal / "max" = at most)
WORLD_CHECKS = (
    ("genuine KITTI: BEV AP50, vehicles >= 10 points", "genuine_kitti", "bev_ap50_min10_points",
     0.7, "min"),
    ("genuine KITTI: false positives per frame (score >= 0.5)", "genuine_kitti",
     "false_positives_per_scan", 2.0, "max"),
    ("genuine KITTI: median yaw error of matched cars (deg)", "genuine_kitti",
     "median_yaw_error_deg", 5.0, "max"),
    ("genuine KITTI: cars at BEV IoU >= 0.7", "genuine_kitti", "vehicles_at_iou70", 1, "min"),
    ("genuine SemanticKITTI: false positives per scan", "genuine_semantickitti",
     "false_positives_per_scan", 3.0, "max"),
    ("genuine SemanticKITTI: centre recall (2 m)", "genuine_semantickitti", "centre_recall_2m",
     0.8, "min"),
    ("each vehicle turned 30 deg: recall of the unturned", "turned_vehicles", "30deg.of_unturned",
     0.9, "min"),
    ("a lone vehicle: recall of the same among others", "isolation", "lone_of_all", 0.8, "min"),
    ("genuine KITTI cars in an empty synthetic street: found (IoU 0.5) of 12",
     "genuine_cars_in_synthetic_street", "found_iou50", 9, "min"),
)  # fmt: skip
# (column title, probe JSON name): the shipped model before the new world, the first weights of
# the new world (shipped until issue 27's 2-hour row), the 2-hour row (shipped now) with the box
# fit of before (the hull's least rectangle) and with the default (the masks' moments)
WORLD_PROBES = (
    ("old world's weights", "old_world"),
    ("new world, 5,400 steps", "world"),
    ("2-hour row, hull boxes, every mask", "world_2h_hull"),
    ("2-hour row, moment boxes, every mask", "world_2h_every_mask"),
    ("2-hour row, moment boxes, masks >= 3 m2", "world_2h"),
)
# the results page adds the second 2-hour row (lr 2e-3, not shipped) and the baseline trained on
# the new world (the model card: the shipped weights and those before them only)
PAGE_WORLD_PROBES = (
    *WORLD_PROBES,
    ("2-hour row, lr 2e-3, masks >= 3 m2", "world_2h_lr2e-3"),
    ("the baseline, new world", "baseline_world"),
)


def _probe_value(result: dict | None, probe: str, key: str) -> float | None:
    value = None if result is None else result["probes"].get(probe)
    for part in key.split("."):
        value = value.get(part) if isinstance(value, dict) else None
    return value


def world_table(folder: Path, columns: tuple[tuple[str, str], ...] = WORLD_PROBES) -> list[str]:
    """Issue 26's targets for the shipped model, before and after the new world, from
    ``docs/results/sim2real_probes_NAME.json``."""
    found = [(title, _load(folder, f"sim2real_probes_{name}")) for title, name in columns]
    lines = [
        "| target | goal | " + " | ".join(f"{title} | verdict" for title, _ in found) + " |",
        "|---|---|" + "---|---|" * len(found),
    ]
    for what, probe, key, goal, sense in WORLD_CHECKS:
        cells = []
        for _, result in found:
            value = _probe_value(result, probe, key)
            ok = None if value is None else (value >= goal if sense == "min" else value <= goal)
            text = "not run" if result is None else _num(value, 2)
            cells.append(f"{text} | {'n/a' if ok is None else ('met' if ok else 'missed')}")
        lines.append(f"| {what} | {'>=' if sense == 'min' else '<='} {goal} | "
                     + " | ".join(cells) + " |")  # fmt: skip
    return lines


def study_table(folder: Path, name: str = "study") -> list[str]:
    """The convergence study of experiments/study.py (``docs/results/study.json``): one line per
    row and seed, in the order they finished, the recipe's row first."""
    study = _load(folder, name)
    if study is None or not study["runs"]:
        return ["not run"]
    runs = sorted(study["runs"], key=lambda r: r["row"] != "recipe")  # stable: finished order
    lines = [
        "| row | what it changes | seed | mask AP50 | mask AP70 | mask AP | mask AP50, vehicles "
        ">= 5 points | periodic val AP50 by step | wall time | machine |",
        "|---" * 10 + "|",
    ]
    for run in runs:
        m = run["metrics"]
        changes = ", ".join(f"`{c}`" for c in run["changes"]) or "(none: the recipe)"
        curve = ", ".join(f"{v['step']}: {_num(v['mask_ap50'])}" for v in run["validation"])
        lines.append(
            f"| {run['row']} | {changes} | {run['seed']} | {_num(m['mask_ap50'])} "
            f"| {_num(m['mask_ap70'])} | {_num(m['mask_ap'])} | {_num(m.get('mask_ap50_min5'))} "
            f"| {curve} | {run['seconds'] / 60:.0f} min | {_machine(run['machine'])} |"
        )
    return lines


def study_verdicts(folder: Path, name: str = "study") -> list[str]:
    """Each changed row of the study against the recipe, seed by seed (mask AP50 of the row minus
    the recipe's on the same seed): issue 27's rule keeps a change only where it wins on both."""
    study = _load(folder, name)
    runs = {} if study is None else {(r["row"], r["seed"]): r["metrics"]["mask_ap50"]
                                     for r in study["runs"]}  # fmt: skip
    lines = [
        "| row | mask AP50 minus the recipe's, by seed | verdict |",
        "|---|---|---|",
    ]
    rows = dict.fromkeys(row for row, _ in runs if row != "recipe")  # first-seen order
    for row in rows:
        gaps = {seed: ap50 - runs[("recipe", seed)] for (r, seed), ap50 in runs.items()
                if r == row and ("recipe", seed) in runs}  # fmt: skip
        cells = ", ".join(f"seed {seed}: {gap:+.1f}" for seed, gap in sorted(gaps.items()))
        if len(gaps) < 2:
            verdict_ = "one seed: not decided"
        elif all(gap > 0 for gap in gaps.values()):
            verdict_ = "wins on both seeds"
        elif all(gap < 0 for gap in gaps.values()):
            verdict_ = "loses on both seeds"
        else:
            verdict_ = "mixed"
        lines.append(f"| {row} | {cells or 'no recipe run on its seed'} | {verdict_} |")
    return lines


# The learning-curve figure: one column per comparison a reader makes, the
# training loss above and validation mask AP50 below; colour = model and schedule, dotted = seed 1.
CURVE_PANELS = (
    ("Co-Win vs baseline, two schedules", ("baseline", "cowin", "baseline_long", "long")),
    (
        "the ablation rows (1,800 steps)",
        ("baseline", "afn", "spcn", "ggit", "cowin", "masked_attention", "no_cpe", "sim2real"),
    ),
    ("seeds 0 and 1", ("baseline", "baseline_seed1", "cowin", "cowin_seed1", "long", "long_seed1")),
    ("real-time config (0.5 m cells) vs main", ("cowin", "realtime", "long", "realtime_long")),
    # the same recipe on the two worlds: each validated on its own world's val scenes
    (
        "the old world and the new (each on its own val)",
        ("long", "baseline_long", "world", "baseline_world", "world_2h", "world_2h_lr2e-3"),
    ),
)
CURVE_STYLE = {  # name: (legend label, colour, line style)
    "baseline": ("baseline", "C1", "-"),
    "baseline_seed1": ("baseline, seed 1", "C1", ":"),
    "baseline_long": ("baseline, 5,400 steps", "saddlebrown", "-"),
    "afn": ("+ AFN", "C4", "-"),
    "spcn": ("+ AFN + SPCN", "C5", "-"),
    "ggit": ("+ AFN + SPCN + GGIT", "C6", "-"),
    "cowin": ("Co-Win", "C0", "-"),
    "cowin_seed1": ("Co-Win, seed 1", "C0", ":"),
    "long": ("Co-Win, 5,400 steps", "navy", "-"),
    "long_seed1": ("Co-Win, 5,400 steps, seed 1", "navy", ":"),
    "masked_attention": ("Co-Win, masked attention", "C8", "-"),
    "no_cpe": ("Co-Win, no window position term", "C9", "-"),
    "sim2real": ("Co-Win, sim-to-real augmentation", "C3", "-"),
    "realtime": ("real-time", "C2", "-"),
    "realtime_long": ("real-time, 5,400 steps", "darkgreen", "-"),
    "world": ("Co-Win, 5,400 steps, new world", "crimson", "-"),
    "baseline_world": ("baseline, 5,400 steps, new world", "darkorange", "-"),
    "world_2h": ("Co-Win, 8,000 steps, lr 1e-3, new world", "magenta", "-"),
    "world_2h_lr2e-3": ("Co-Win, 7,200 steps, lr 2e-3, new world", "purple", "-"),
}
LOSS_WINDOW = 5  # log points (every 50 steps) in the loss's moving mean: 250 steps
CURVES_NOTE = (
    "Loss: mean over 250 steps. Val: filled circles = periodic validation (50 scenes) with our "
    "post-processing; hollow = the literal §3.5 post-processing of the runs made before it "
    "changed (not comparable with filled); star = the final score on 200 val scenes, our "
    "post-processing (the tables above)."
)


def _smoothed(steps: list[int], values: list[float]) -> tuple[list[float], list[float]]:
    """A centred moving mean over `LOSS_WINDOW` points (shorter runs: unsmoothed)."""
    if len(values) < LOSS_WINDOW:
        return steps, values
    kernel = [1.0 / LOSS_WINDOW] * LOSS_WINDOW
    import numpy as np

    half = LOSS_WINDOW // 2
    return list(steps[half : len(steps) - half]), list(np.convolve(values, kernel, "valid"))


def _curve_panel(loss_ax, ap_ax, folder: Path, title: str, names: tuple[str, ...]) -> None:
    """One column: each run's smoothed loss, periodic val AP50 and final val AP50 (the stars of
    runs ending at one step are spread a little along x, so that each can be seen)."""
    last = max((_load(folder, f"train_{n}") or {"summary": {"step": 0}})["summary"]["step"]
               for n in names)  # fmt: skip
    for k, name in enumerate(names):
        run, final = _load(folder, f"train_{name}"), _load(folder, f"val_{name}")
        if run is None:
            continue
        label, colour, style = CURVE_STYLE[name]
        losses = run["train_loss_every_50"]
        steps, values = _smoothed([r["step"] for r in losses], [r["loss"] for r in losses])
        loss_ax.plot(steps, values, color=colour, ls=style, lw=1.4, label=label)
        rows = run["validation"]
        hollow = periodic_post(run) != "ours"
        ap_ax.plot(
            [r["step"] for r in rows], [r["mask_ap50"] for r in rows], color=colour, ls=style,
            marker="o", ms=5, mfc="white" if hollow else colour, lw=1.2, label=label,
        )  # fmt: skip
        if final is not None:
            spread = (k - (len(names) - 1) / 2) * 0.012 * last
            ap_ax.plot(run["summary"]["step"] + spread, final["metrics"]["mask_ap50"],
                       marker="*", ms=12, color=colour, mec="black", mew=0.5)  # fmt: skip
    loss_ax.set_title(title, fontsize=10)
    ap_ax.set(xlabel="step")
    for ax in (loss_ax, ap_ax):
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
    if ap_ax.get_legend_handles_labels()[0]:  # a panel none of whose runs exists has no key
        ap_ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2,
                     frameon=False)  # fmt: skip


def plot_curves(folder: Path, out: Path) -> bool:
    """`CURVE_PANELS` as small multiples, from the committed train_*.json and val_*.json."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not any(_load(folder, f"train_{name}") for name in CURVE_STYLE):
        return False
    figure, axes = plt.subplots(
        2, len(CURVE_PANELS), figsize=(4.2 * len(CURVE_PANELS), 7.4), sharey="row",
        sharex="col", gridspec_kw={"height_ratios": [1, 1]},
    )  # fmt: skip
    for column, (title, names) in enumerate(CURVE_PANELS):
        _curve_panel(axes[0, column], axes[1, column], folder, title, names)
    axes[0, 0].set(ylabel="training loss (all layers)")
    axes[1, 0].set(ylabel="val mask AP50 (%)")
    figure.text(0.5, 0.01, CURVES_NOTE, ha="center", va="bottom", fontsize=8, wrap=True)
    figure.tight_layout(rect=(0, 0.05, 1, 1))
    figure.savefig(out, dpi=110)
    plt.close(figure)
    return True


def plot_completion(folder: Path, models: tuple[str, ...], out: Path) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    found = {n: _load(folder, f"val_{n}") for n in models}
    found = {n: r["completion"] for n, r in found.items() if r and "completion" in r}
    if not found:
        return False
    figure, ax = plt.subplots(figsize=(5.5, 5.0))
    for name, done in found.items():
        bins = [b for b in done["bins"] if b["count"]]
        centres = [(b["low"] + b["high"]) / 2 for b in bins]
        ax.plot(
            centres, [b["mean_iou"] for b in bins], "o-", color=COLOURS[name], label=LABELS[name]
        )
    ax.plot([0, 1], [0, 1], ":", color="grey", label="IoU of the visible part alone (about)")
    ax.axhline(0.8, color="red", lw=0.8, ls="--", label="target 0.8 (>= 30 % visible)")
    ax.set(xlabel="visible fraction of the footprint", ylabel="IoU with the complete footprint",
           xlim=(0, 1), ylim=(0, 1), title="boundary completion, synthetic val")  # fmt: skip
    ax.grid(alpha=0.3)  # the legend below the axes: inside, it hid the target line
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.15), frameon=False)
    figure.tight_layout()
    figure.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(figure)
    return True


def write_report(folder: Path, page: Path) -> None:
    template = (Path(__file__).with_name("results_template.md")).read_text()
    pair = ("cowin", "long", "baseline", "baseline_long")  # both models on both schedules
    real = ("cowin", "sim2real", "baseline")  # the sim-to-real rows: before / after / baseline
    curves = plot_curves(folder, folder / "curves.png")
    completion = plot_completion(folder, pair, folder / "completion.png")
    text = template.format(
        summary="\n".join(summary_table(folder)),
        targets="\n".join(targets_table(folder)),
        training="\n".join(training_table(folder)),
        val="\n".join(val_table(folder)),
        seeds="\n".join(seed_table(folder)),
        schedule="\n".join(schedule_table(folder)),
        realtime="\n".join(realtime_table(folder)),
        kitti_synthetic="\n".join(kitti_table(folder, "kitti", pair)),
        completion="\n".join(completion_table(folder, pair)),
        real_kitti="\n".join(kitti_table(folder, "real", (*real, *LONG))),
        real_masks="\n".join(real_masks_table(folder, (*real, *LONG))),
        sim2real="\n".join(sim2real_table(folder, real)),
        tune="\n".join(tune_table(folder)),
        boxfit="\n".join(boxfit_table(folder)),
        minarea="\n".join(minarea_table(folder)),
        post="\n".join(
            val_table(folder, ("cowin", "cowin_literal", "baseline", "baseline_literal"))
        ),
        waymo="\n".join(waymo_table(folder)),
        finetune="\n".join(finetune_table(folder)),
        waymo_long="\n".join(waymo_table(folder, "long", "waymo_long")),
        world_training="\n".join(training_table(folder, WORLD_ROWS)),
        world_margin="\n".join(margin_table(folder, *WORLD_PAIR)),
        world_val="\n".join(val_table(folder, NEW_WORLD)),
        world_real_kitti="\n".join(kitti_table(folder, "real", ("long", *WORLD_ROWS))),
        world_real_masks="\n".join(real_masks_table(folder, ("long", *WORLD_ROWS))),
        world_targets="\n".join(world_table(folder, PAGE_WORLD_PROBES)),
        study="\n".join(study_table(folder)),
        study_verdicts="\n".join(study_verdicts(folder)),
        curves_png="![learning curves](results/curves.png)" if curves else "(no run yet)",
        completion_png="![footprint IoU against visibility](results/completion.png)"
        if completion
        else "(not run)",
    )
    page.write_text(text)
    print(f"wrote {page}")
    card = page.with_name("model-card.md")
    main = (SHIPPED,)
    run = _load(folder, f"train_{SHIPPED}")
    card.write_text(
        Path(__file__)
        .with_name("model_card_template.md")
        .read_text()
        .format(
            name=SHIPPED,
            config_file=CONFIGS[SHIPPED],
            run_dir=run["run_dir"] if run else f"runs/{SHIPPED}",
            steps=run["summary"]["step"] if run else "?",
            training="\n".join(training_table(folder, main)),
            val="\n".join(val_table(folder, main)),
            kitti_synthetic="\n".join(kitti_table(folder, "kitti", main)),
            completion="\n".join(completion_table(folder, main)),
            real_kitti="\n".join(kitti_table(folder, "real", main)),
            real_masks="\n".join(real_masks_table(folder, main)),
            world_targets="\n".join(world_table(folder)),
        )
    )
    print(f"wrote {card}")
