"""experiments.report: docs/results.md holds the numbers of the JSON files and nothing else."""

import importlib.util
import itertools
import json
from pathlib import Path

import pytest

REPORT = Path(__file__).resolve().parents[1] / "experiments" / "report.py"


@pytest.fixture(scope="module")
def report():
    spec = importlib.util.spec_from_file_location("results_report", REPORT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _bins(mean: float) -> list[dict]:
    edges = [k / 10 for k in range(11)]
    row = {"count": 2, "mean_iou": mean, "median_iou": mean, "share_iou_80": 0.5}
    return [{"low": lo, "high": hi, **row} for lo, hi in itertools.pairwise(edges)]


def _val(ap50: float, ap70: float, completion: float) -> dict:
    metrics = {"mask_ap": 1.0, "mask_ap50": ap50, "mask_ap70": ap70, "miou": 60.0,
               "iou_vehicle": 30.0, "num_gt": 123.0, "num_pred": 45.0}  # fmt: skip
    done = {"vehicles": 20, "unknown_visibility": 0, "mean_iou_visible_30": completion,
            "share_iou_80_visible_30": 0.25, "bins": _bins(completion)}  # fmt: skip
    return {"metrics": metrics, "completion": done}


def test_tables_come_from_the_files(report, tmp_path: Path) -> None:
    shipped = tmp_path / f"val_{report.SHIPPED}.json"  # the model card's row
    shipped.write_text(json.dumps(_val(60.0, 20.0, 0.6875)))
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(87.25, 12.5, 0.8125)))
    (tmp_path / "val_baseline.json").write_text(json.dumps(_val(40.0, 6.0, 0.5)))
    page = tmp_path / "results.md"
    report.write_report(tmp_path, page)
    text = page.read_text()
    assert "| Co-Win (full) | every mask | 1.0 | 87.2 | 12.5 | 60.0 | 30.0 | 123 | 45 |" in text
    assert "| + AFN | | not run |" in text  # a row without a file says so
    assert "| Co-Win mask AP50 >= 85 | 87.2 | met |" in text
    assert "| Co-Win mask AP70 >= baseline + 5 (same schedule) | 6.5 | met |" in text
    assert "| 0.812 | met |" in text
    card_iou = json.loads(shipped.read_text())["completion"]["mean_iou_visible_30"]
    assert f"{card_iou:.3f}" in (tmp_path / "model-card.md").read_text()
    assert (tmp_path / "completion.png").is_file() and not (tmp_path / "curves.png").exists()


def test_missed_targets_say_so(report, tmp_path: Path) -> None:
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(4.9, 0.2, 0.378)))
    lines = report.targets_table(tmp_path)
    assert any(line.startswith("| Co-Win mask AP50 >= 85 | 4.9 | missed |") for line in lines)
    assert any("same schedule) | n/a | not measured | n/a | not measured (no Co-Win run" in line
               for line in lines)  # fmt: skip


def test_longer_schedule_is_checked_against_the_targets_too(report, tmp_path: Path) -> None:
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(30.0, 6.0, 0.45)))
    (tmp_path / "val_long.json").write_text(json.dumps(_val(86.0, 20.0, 0.625)))
    lines = report.targets_table(tmp_path)
    assert "| Co-Win mask AP50 >= 85 | 30.0 | missed | 86.0 | met |" in lines
    assert any("| 0.450 | missed | 0.625 | missed |" in line for line in lines)
    assert any("not measured (no baseline at 5,400 steps)" in line for line in lines)
    run = {
        "config": "postprocess:\n  mask_score: true\n  components: largest\n",
        "summary": {"step": 5400, "seconds": 600.0},
        "validation": [{"step": 1800, "mask_ap50": 3.25}, {"step": 5400, "mask_ap50": 9.5}],
    }
    (tmp_path / "train_long.json").write_text(json.dumps(run))
    rows = report.schedule_table(tmp_path)
    assert any(row.startswith("| Co-Win (full) | not run |") for row in rows)  # no train_cowin
    long_row = next(row for row in rows if row.startswith("| Co-Win (full), 3x schedule"))
    assert "| 5400 | 10 min | 86.0 | 20.0 | 1.0 | 0.625 | n/a | n/a |" in long_row
    assert long_row.endswith("| 1800: 3.2, 5400: 9.5 (ours post-processing) |")
    assert report.periodic_post({"config": "postprocess:\n  mask_score: false\n"}) == "literal"


def test_longer_schedule_margin_is_over_the_baseline_on_that_schedule(report, tmp_path) -> None:
    (tmp_path / "val_baseline.json").write_text(json.dumps(_val(20.0, 5.0, 0.4)))
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(30.0, 6.0, 0.45)))
    (tmp_path / "val_long.json").write_text(json.dumps(_val(55.0, 20.5, 0.625)))
    (tmp_path / "val_baseline_long.json").write_text(json.dumps(_val(40.0, 14.25, 0.5)))
    margin = next(line for line in report.targets_table(tmp_path) if "baseline + 5" in line)
    assert margin.endswith("| 1.0 | missed | 6.2 | met |")  # 20.5 - 14.25, not 20.5 - 5.0
    (tmp_path / "val_long_seed1.json").write_text(json.dumps(_val(46.0, 17.5, 0.55)))
    repeat = next(line for line in report.targets_table(tmp_path) if "seed 1" in line)
    assert repeat.endswith("| n/a | not measured | 3.2 | missed |")  # 17.5 - 14.25


def test_waymo_table_has_every_range_band(report, tmp_path: Path) -> None:
    def levels(ap: float) -> dict:
        return {f"LEVEL_{k}": {"mAP": ap, "mAPH": ap / 2, "num_gt": 10 * k} for k in (1, 2)}

    bands = {"[0, 30)": levels(12.5), "[30, 50)": levels(2.0), "[50, +inf)": levels(0.0)}
    scores = {"classes": {"vehicle": levels(7.25)}, "ranges": {"vehicle": bands}}
    (tmp_path / "waymo_cowin.json").write_text(json.dumps({"by_range": {"bev": scores}}))
    lines = report.waymo_table(tmp_path)
    assert "| bev | all | 7.25 | 3.62 | 10 | 7.25 | 3.62 | 20 |" in lines
    assert "| bev | [0, 30) | 12.50 | 6.25 | 10 | 12.50 | 6.25 | 20 |" in lines
    assert len(lines) == 2 + 4
    assert report.waymo_table(tmp_path / "none") == ["not run"]
    # a second run under its own names, with the mask metrics of the same frames
    metrics = {"mask_ap50": 31.25, "mask_ap70": 4.0, "miou": 60.0, "num_gt": 900, "num_pred": 700}
    checkpoint = {"frames": 80, "metrics": metrics}
    long = {"by_range": {"bev": scores}, "checkpoint_report": checkpoint}
    (tmp_path / "waymo_long.json").write_text(json.dumps(long))
    lines = report.waymo_table(tmp_path, "long", "waymo_long")
    assert lines[0].startswith("Masks on the same 80 val frames") and "mask AP50 31.2" in lines[0]
    assert "| bev | all | 7.25 | 3.62 | 10 | 7.25 | 3.62 | 20 |" in lines


def _real(ap50: float) -> dict:
    """A real_NAME.json's mask part: `cowin evaluate masks --json` prints AP in percent."""
    overall = {"AP": ap50 / 4, "AP50": ap50, "AP70": 0.0, "num_gt": 24, "num_pred": 60}
    return {"frames": 3, "overall": overall, "miou": {"iou_vehicle": 21.25}}


def test_real_mask_ap_is_printed_in_the_files_percent(report, tmp_path: Path) -> None:
    (tmp_path / "real_baseline.json").write_text(
        json.dumps({"kitti": {}, "semantickitti_masks": _real(0.3094)})
    )
    lines = report.real_masks_table(tmp_path, ("baseline",))
    assert "| PointPillars + ResNet-50 (baseline) | 3 | 24 | 60 | 0.3 | 0.1 | 21.2 |" in lines


def test_sim2real_table_has_a_row_per_probe_and_model(report, tmp_path: Path) -> None:
    headline = {"kitti_bev_r40_moderate_0.7": 0.0, "kitti_bev_r40_moderate_0.5": 12.5,
                "semantickitti_mask_ap50": 1.0726, "semantickitti_predictions": 71,
                "semantickitti_iou_vehicle": 16.75}  # fmt: skip
    probes = {"original": {"headline": headline}, "z_up": {"headline": headline}}
    (tmp_path / "sim2real_cowin.json").write_text(json.dumps({"probes": probes}))
    lines = report.sim2real_table(tmp_path, ("cowin", "baseline"))
    assert (
        "| original (the scans as they are) | Co-Win (full) | 0.00 | 12.50 | 1.1 | 71 | 16.8 |"
        in (lines)
    )
    assert (
        "| z_up (every point 0.1 m higher) | PointPillars + ResNet-50 (baseline) | not run |"
        in (" ".join(lines))
    )
    assert sum("intensity_zero" in line and "not run" in line for line in lines) == 2
    assert report.sim2real_table(tmp_path / "none", ("cowin",)) == ["not run"]


def test_tune_table_reads_both_halves(report, tmp_path: Path) -> None:
    half = {"mask_ap50": 30.25, "mask_ap70": 5.0, "miou": 70.0}
    other = {"mask_ap50": 10.0, "mask_ap70": 1.0, "miou": 71.0}
    variants = {"ours (both)": {"train": half, "val": other}}
    (tmp_path / "tune_cowin.json").write_text(json.dumps({"variants": variants}))
    assert "| ours (both) | 30.2 | 10.0 | 5.0 | 1.0 | 70.0 | 71.0 |" in report.tune_table(tmp_path)
    assert report.tune_table(tmp_path, "baseline") == ["not run"]


def _car(bev: list[float], bev_3d: list[float]) -> dict:
    return {"bev": {"R40": bev}, "3d": {"R40": bev_3d}}


def test_boxfit_table_reads_the_moderate_column_of_each_fit(report, tmp_path: Path) -> None:
    fits = {
        "hull": {"overlap_0.7": _car([9, 2.5, 9], [9, 0.25, 9]),
                 "overlap_0.5": _car([9, 40.5, 9], [9, 28.5, 9])},
        "soft_moments": {"overlap_0.7": _car([9, 15.75, 9], [9, 4.5, 9]),
                         "overlap_0.5": _car([9, 46.0, 9], [9, 36.75, 9])},
    }  # fmt: skip
    (tmp_path / "boxfit_world_2h.json").write_text(json.dumps({"fits": fits}))
    lines = report.boxfit_table(tmp_path)
    assert "| least rectangle of the cells' hull (before) | 2.50 | 40.50 | 0.25 | 28.50 |" in lines
    assert any(line.endswith("(default) | 15.75 | 46.00 | 4.50 | 36.75 |") for line in lines)
    assert report.boxfit_table(tmp_path, "baseline") == ["not run"]


def test_kitti_table_names_the_box_fit_and_older_files_are_the_hull(report, tmp_path) -> None:
    scores = {"overlap_0.7": _car([1, 2, 3], [4, 5, 6]), "overlap_0.5": _car([7, 8, 9], [1, 2, 3])}
    (tmp_path / "kitti_world.json").write_text(json.dumps(scores))  # written before the knob
    moments = {**scores, "postprocess": {"box_fit": "soft_moments"}}
    (tmp_path / "kitti_world_2h.json").write_text(json.dumps(moments))
    lines = report.kitti_table(tmp_path, "kitti", ("world", "world_2h"))
    world, shipped = report.LABELS["world"], report.LABELS["world_2h"]
    assert (
        f"| {world} | hull | every mask | 0.7 | 1.00 | 2.00 | 3.00 | 4.00 | 5.00 | 6.00 |" in lines
    )
    row = (
        f"| {shipped} | soft_moments | every mask | 0.5 | 7.00 | 8.00 | 9.00 | 1.00 | 2.00 | 3.00 |"
    )
    assert row in lines


def test_the_smallest_mask_comes_from_the_record_or_the_command(report) -> None:
    assert report.smallest_mask({"postprocess": {"min_mask_area": 3.0}}) == "3 m2"
    assert report.smallest_mask({"postprocess": {"min_mask_area": 0.0}}) == "every mask"
    val = {"command": "cowin evaluate checkpoint --set postprocess.min_mask_area=2.5 --json"}
    assert report.smallest_mask(val) == "2.5 m2"
    kitti = {"commands": ["cowin generate", "cowin predict --set postprocess.min_mask_area=3.0"]}
    assert report.smallest_mask(kitti) == "3 m2"
    assert report.smallest_mask({"command": "cowin evaluate checkpoint --json"}) == "every mask"


def test_minarea_table_reads_each_area(report, tmp_path: Path) -> None:
    def row(bev7: float, bev5: float, ap50: float) -> dict:
        car = {"overlap_0.7": _car([9, bev7, 9], [9, 1.5, 9]),
               "overlap_0.5": _car([9, bev5, 9], [9, 9, 9])}  # fmt: skip
        masks = {"mask_ap50": ap50, "mask_ap": ap50 / 4}
        return car | {"masks_train": masks, "masks_val": masks}

    areas = {"0": row(15.5, 46.0, 37.25), "3": row(16.75, 48.75, 39.75)}
    (tmp_path / "minarea_world_2h.json").write_text(json.dumps({"areas": areas}))
    lines = report.minarea_table(tmp_path)
    assert "| every mask | 15.50 | 46.00 | 1.50 | 37.2 | 37.2 | 9.3 |" in lines
    assert "| 3 m2 | 16.75 | 48.75 | 1.50 | 39.8 | 39.8 | 9.9 |" in lines
    assert report.minarea_table(tmp_path, "baseline") == ["not run"]


def test_realtime_accuracy_is_compared_on_one_schedule(report, tmp_path: Path) -> None:
    """Issue 11 item 4: the real-time row is within 3 points of mask AP50 of the main model
    trained on the same schedule, never of the main model on another one."""
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(31.25, 6.0, 0.45)))
    (tmp_path / "val_realtime.json").write_text(json.dumps(_val(27.5, 5.5, 0.4375)))
    (tmp_path / "val_long.json").write_text(json.dumps(_val(54.5, 20.0, 0.625)))
    (tmp_path / "val_realtime_long.json").write_text(json.dumps(_val(52.0, 19.0, 0.6)))
    short, long = report.realtime_table(tmp_path)[2:]
    assert short == "| 1,800 steps | 31.2 | 27.5 | -3.8 | missed | 6.0 | 5.5 | 0.450 | 0.438 |"
    assert long == "| 5,400 steps | 54.5 | 52.0 | -2.5 | met | 20.0 | 19.0 | 0.625 | 0.600 |"
    (tmp_path / "val_realtime_long.json").unlink()
    assert "| n/a | not measured |" in report.realtime_table(tmp_path)[3]


def test_seed_table_pairs_each_row_with_its_repeat(report, tmp_path: Path) -> None:
    (tmp_path / "val_long.json").write_text(json.dumps(_val(54.5, 20.0, 0.625)))
    lines = report.seed_table(tmp_path)
    long = report.LABELS["long"]
    assert f"| {long} | mask AP50 | 54.5 | not run | n/a |" in lines  # the repeat has no file yet
    (tmp_path / "val_long_seed1.json").write_text(json.dumps(_val(50.0, 18.5, 0.6)))
    lines = report.seed_table(tmp_path)
    assert f"| {long} | mask AP50 | 54.5 | 50.0 | -4.5 |" in lines
    assert f"| {long} | footprint IoU, >= 30 % visible | 0.625 | 0.600 | -0.025 |" in lines
    assert len(lines) == 2 + len(report.SEED_PAIRS) * len(report.SPREAD_METRICS)


def test_summary_table_heads_the_page(report, tmp_path: Path) -> None:
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(31.25, 6.0, 0.4375)))
    kitti = {f"overlap_{o}": {"bev": {"R40": [1.0, bev, 3.0]}} for o, bev in
             (("0.7", 4.125), ("0.5", 34.875))}  # fmt: skip
    (tmp_path / "kitti_cowin.json").write_text(json.dumps(kitti))
    lines = report.summary_table(tmp_path)
    row = "| Co-Win (full) | old | 1.0 | 31.2 | 6.0 | 60.0 | 4.12 / 34.88 | 0.438 | n/a |"
    assert lines[2:] == [row]  # the only row with a val file
    (tmp_path / f"val_{report.NEW_WORLD[0]}.json").write_text(json.dumps(_val(1.0, 2.0, 0.5)))
    assert report.summary_table(tmp_path)[-1].split(" | ")[1] == "new"  # the world it saw
    (tmp_path / "kitti_cowin.json").unlink()  # the page's KITTI tables need every metric
    page = tmp_path / "results.md"
    report.write_report(tmp_path, page)
    text = page.read_text()
    first = text.index("| Co-Win (full) | old | 1.0 | 31.2 |")
    assert text.index("## Summary") < first < text.index("## Issue 10's targets")


def test_the_committed_page_holds_the_committed_numbers(report) -> None:
    """docs/results.md's summary is what `report` writes from docs/results/ today: a JSON file
    scored again, or a row added, without `python -m experiments.results report` fails here."""
    repo = REPORT.parents[1]
    text = (repo / "docs" / "results.md").read_text()
    table = "\n".join(report.summary_table(repo / "docs" / "results"))
    assert table in text
    assert table.count("\n") >= 3  # the header, its rule and at least two rows


def test_every_trained_row_is_in_a_curve_panel(report) -> None:
    """No committed run drops out of the learning-curve figure, and each panel stays small."""
    shown = {name for _, names in report.CURVE_PANELS for name in names}
    trained = {path.stem.removeprefix("train_") for path in REPORT.parents[1].glob(
        "docs/results/train_*.json")} & set(report.LABELS)  # fmt: skip
    assert trained and trained <= shown <= set(report.CURVE_STYLE) <= set(report.LABELS)
    assert max(len(names) for _, names in report.CURVE_PANELS) <= 8
    for _, names in report.CURVE_PANELS:  # within a panel, no two runs look alike
        panel = [report.CURVE_STYLE[n][1:] for n in names]
        assert len(set(panel)) == len(panel), names


def test_curves_are_drawn_from_the_train_files(report, tmp_path: Path) -> None:
    run = {
        "config": "postprocess:\n  mask_score: true\n  components: largest\n",
        "summary": {"step": 300},
        "validation": [{"step": 150, "mask_ap50": 3.0}, {"step": 300, "mask_ap50": 9.5}],
        "train_loss_every_50": [{"step": 50 * k, "loss": 20.0 - k} for k in range(1, 7)],
    }
    assert not report.plot_curves(tmp_path, tmp_path / "curves.png")  # nothing to draw
    (tmp_path / "train_cowin.json").write_text(json.dumps(run))
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(31.25, 6.0, 0.45)))
    assert report.plot_curves(tmp_path, tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 10_000
    assert report._smoothed([1, 2, 3, 4, 5, 6], [5.0, 0, 5, 0, 5, 0]) == ([3, 4], [3.0, 2.0])


def test_finetune_table_reports_before_and_after(report, tmp_path: Path) -> None:
    def scored(bev5: float, ap50: float, fitted: float, predictions: int) -> dict:
        boxes = {"R40": [0.0, bev5, 0.0]}
        kitti = {"overlap_0.7": {"bev": {"R40": [0, 0, 0]}, "3d": {"R40": [0, 0, 0]}},
                 "overlap_0.5": {"bev": boxes, "3d": boxes}}  # fmt: skip
        return {"kitti": kitti, "kitti_masks": {"AP50": ap50, "num_pred": predictions},
                "training_scans_masks": {"mask_ap50": fitted}}  # fmt: skip

    machine = {"cpu": "AMD EPYC", "cpu_bf16": [], "torch": "2.13", "threads": 1}
    result = {"steps": 300, "seed": 0, "train_seconds": 132.0, "wall_seconds": 168.0,
              "machine": machine, "train": {"summary": {"skipped_steps": 0}},
              "before": scored(0.9, 16.59, 1.98, 227),
              "after": scored(0.0, 9.5, 83.9, 43)}  # fmt: skip
    assert report.finetune_table(tmp_path) == ["not run"]
    (tmp_path / "finetune_custom.json").write_text(json.dumps(result))
    lines = report.finetune_table(tmp_path)
    assert "| shipped (before) | 0.00 / 0.90 | 0.00 / 0.90 | 16.6 | 227 | 2.0 |" in lines
    assert "| fine-tuned 300 steps | 0.00 / 0.00 | 0.00 / 0.00 | 9.5 | 43 | 83.9 |" in lines
    assert "After fine-tuning: KITTI mask AP50 16.6 -> 9.5 (down); KITTI BEV AP at 0.5 0.90 -> " \
           "0.00 (down); the training scans' mask AP50 2.0 -> 83.9 (up)." in lines  # fmt: skip
    assert any(line.startswith("Seed 0, 300 steps of batch 1 in 2.2 min") for line in lines)


def test_the_world_targets_read_the_probe_files_and_say_met_or_missed(
    report, tmp_path: Path
) -> None:
    probes = {
        "genuine_kitti": {"bev_ap50_min10_points": 0.75, "false_positives_per_scan": 2.5,
                          "median_yaw_error_deg": None, "vehicles_at_iou70": 1},
        "turned_vehicles": {"30deg": {"of_unturned": 0.95}},
    }  # fmt: skip
    (tmp_path / "sim2real_probes_world.json").write_text(json.dumps({"probes": probes}))
    lines = report.world_table(tmp_path)
    assert lines[0] == (
        "| target | goal | old world's weights | verdict | new world, 5,400 steps | verdict "
        "| 2-hour row, hull boxes, every mask | verdict | 2-hour row, moment boxes, every mask "
        "| verdict | 2-hour row, moment boxes, masks >= 3 m2 | verdict |"
    )
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[2:] for line in lines[2:]}
    kitti_ap, kitti_fp, yaw = (f"genuine KITTI: {what}" for what in (
        "BEV AP50, vehicles >= 10 points", "false positives per frame (score >= 0.5)",
        "median yaw error of matched cars (deg)"))  # fmt: skip
    # no old-world file and no 2-hour files here
    assert rows[kitti_ap] == ["not run", "n/a", "0.75", "met", *["not run", "n/a"] * 2,
                              "not run", "n/a |"]  # fmt: skip
    assert rows[kitti_fp][2:4] == ["2.50", "missed"]  # at most 2: missed
    assert rows[yaw][2:4] == ["n/a", "n/a"]  # no value: no verdict
    assert rows["each vehicle turned 30 deg: recall of the unturned"][2:4] == ["0.95", "met"]
    assert rows["a lone vehicle: recall of the same among others"][2:4] == ["n/a", "n/a"]


def test_margin_table_subtracts_the_second_row_and_checks_the_target(report, tmp_path) -> None:
    first, second = report.WORLD_PAIR
    (tmp_path / f"val_{first}.json").write_text(json.dumps(_val(30.5, 9.25, 0.5)))
    (tmp_path / f"val_{second}.json").write_text(json.dumps(_val(20.0, 3.0, 0.25)))
    kitti = {f"overlap_{o}": {"bev": {"R40": [0.0, bev, 0.0]}} for o, bev in
             (("0.7", 2.5), ("0.5", 30.0))}  # fmt: skip
    (tmp_path / f"kitti_{first}.json").write_text(json.dumps(kitti))
    lines = report.margin_table(tmp_path, first, second)
    assert "| mask AP50 | 30.5 | 20.0 | 10.5 |" in lines
    assert "| mask AP70 | 9.2 | 3.0 | 6.2 |" in lines
    assert "| footprint IoU, >= 30 % visible | 0.500 | 0.250 | 0.250 |" in lines
    assert "| KITTI BEV AP R40 moderate, 0.7 | 2.50 | n/a | n/a |" in lines  # no baseline file
    assert lines[-1].endswith("| met |")  # 6.25 >= 5
    (tmp_path / f"val_{second}.json").write_text(json.dumps(_val(20.0, 5.0, 0.25)))
    assert report.margin_table(tmp_path, first, second)[-1].endswith("| missed |")
    (tmp_path / f"val_{second}.json").unlink()
    assert report.margin_table(tmp_path, first, second)[-1].endswith("| not measured |")


def _study_run(row: str, seed: int, ap50: float) -> dict:
    machine = {"cpu": "Test CPU", "cpu_bf16": [], "torch": "2.13.0", "threads": 1}
    metrics = {"mask_ap50": ap50, "mask_ap70": 1.0, "mask_ap": 2.0, "mask_ap50_min5": ap50 + 1}
    return {"row": row, "seed": seed, "changes": [] if row == "recipe" else [f"x.{row}=1"],
            "metrics": metrics, "validation": [{"step": 600, "mask_ap50": ap50 / 2}],
            "seconds": 600.0, "machine": machine}  # fmt: skip


def test_study_table_and_verdicts_compare_each_row_with_the_recipe_on_its_seed(report, tmp_path):
    found = (("lr", 0, 17.5), ("recipe", 0, 12.0), ("recipe", 1, 10.0), ("lr", 1, 15.0),
             ("cheap", 0, 4.75), ("mixed", 0, 13.0), ("mixed", 1, 9.0), ("lost", 0, 1.0),
             ("lost", 1, 2.0))  # fmt: skip
    runs = [_study_run(*run) for run in found]
    (tmp_path / "study.json").write_text(json.dumps({"steps": 1800, "runs": runs}))
    table = report.study_table(tmp_path)
    assert table[2].startswith("| recipe | (none: the recipe) | 0 | 12.0 |")  # the recipe first
    assert "| lr | `x.lr=1` | 0 | 17.5 | 1.0 | 2.0 | 18.5 | 600: 8.8 | 10 min |" in table[4]
    verdicts = report.study_verdicts(tmp_path)
    assert verdicts[2:] == [
        "| lr | seed 0: +5.5, seed 1: +5.0 | wins on both seeds |",
        "| cheap | seed 0: -7.2 | one seed: not decided |",
        "| mixed | seed 0: +1.0, seed 1: -1.0 | mixed |",
        "| lost | seed 0: -11.0, seed 1: -8.0 | loses on both seeds |",
    ]
    assert report.study_table(tmp_path / "none") == ["not run"]


def test_the_page_adds_the_baseline_column_to_the_world_targets(report, tmp_path: Path) -> None:
    """The results page scores the second 2-hour row and the new world's baseline on issue 26's
    probes too; the model card keeps the shipped checkpoint's columns only."""
    probes = {"genuine_kitti": {"false_positives_per_scan": 1.25}}
    (tmp_path / "sim2real_probes_baseline_world.json").write_text(json.dumps({"probes": probes}))
    (tmp_path / f"val_{report.SHIPPED}.json").write_text(json.dumps(_val(20.0, 1.0, 0.4)))
    page = tmp_path / "results.md"
    report.write_report(tmp_path, page)
    header = (
        "| target | goal | old world's weights | verdict | new world, 5,400 steps | verdict "
        "| 2-hour row, hull boxes, every mask | verdict | 2-hour row, moment boxes, every mask "
        "| verdict | 2-hour row, moment boxes, masks >= 3 m2 | verdict |"
    )
    second = " 2-hour row, lr 2e-3, masks >= 3 m2 | verdict |"
    assert f"{header}{second} the baseline, new world | verdict |" in page.read_text()
    assert "| 1.25 | met |" in page.read_text()  # at most 2 false positives a frame
    card = (tmp_path / "model-card.md").read_text()
    assert f"{header}\n" in card
    assert "the baseline, new world" not in card and "1.25" not in card and "lr 2e-3" not in card
