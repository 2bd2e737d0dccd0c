"""experiments/report.py: docs/results.md holds the numbers of the JSON files and nothing else."""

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
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(87.25, 12.5, 0.8125)))
    (tmp_path / "val_baseline.json").write_text(json.dumps(_val(40.0, 6.0, 0.5)))
    page = tmp_path / "results.md"
    report.write_report(tmp_path, page)
    text = page.read_text()
    assert "| Co-Win (full) | 1.0 | 87.2 | 12.5 | 60.0 | 30.0 | 123 | 45 |" in text
    assert "| + AFN | not run |" in text  # a row without a file says so
    assert "| Co-Win mask AP50 >= 85 | 87.2 | met |" in text
    assert "| Co-Win mask AP70 >= baseline + 5 | 6.5 | met |" in text
    assert "| 0.812 | met |" in text
    assert "0.812" in (tmp_path / "model-card.md").read_text()
    assert (tmp_path / "completion.png").is_file() and not (tmp_path / "curves.png").exists()


def test_missed_targets_say_so(report, tmp_path: Path) -> None:
    (tmp_path / "val_cowin.json").write_text(json.dumps(_val(4.9, 0.2, 0.378)))
    lines = report.targets_table(tmp_path)
    assert "| Co-Win mask AP50 >= 85 | 4.9 | missed |" in lines
    assert any("baseline + 5 | n/a | not measured" in line for line in lines)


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
