"""Golden tests of the boundary-completion analysis (§3.3)."""

import numpy as np
import pytest

from cowin.eval.completion import (
    CompletionRow,
    best_ratios,
    completion_analysis,
    predicted_rows,
)


def _rows(table):
    return [
        CompletionRow(key=key, scan=scan, observed_area=obs, complete_area=full)
        for key, scan, obs, full in table
    ]


OBSERVED = _rows(
    [
        ("a", "s0", 2.0, 10.0),
        ("a", "s1", 5.0, 10.0),
        ("a", "s2", 4.0, 10.0),  # best 0.5
        ("b", "s0", 0.5, 10.0),  # best 0.05: below the 0.1 default, excluded
        ("c", "s1", 9.0, 10.0),  # 0.9
        ("d", "s2", 4.0, 4.0),  # 1.0
    ]
)


def test_best_ratio_per_instance():
    assert best_ratios(OBSERVED) == pytest.approx({"a": 0.5, "b": 0.05, "c": 0.9, "d": 1.0})


def test_summary_statistics_by_hand():
    summary = completion_analysis(OBSERVED).observed
    assert (summary.count, summary.excluded) == (3, 1)
    assert summary.mean == pytest.approx(0.8)
    assert summary.median == pytest.approx(0.9)
    assert (summary.q1, summary.q3) == pytest.approx((0.7, 0.95))  # linear interpolation
    assert summary.histogram_counts == (0, 0, 0, 0, 0, 1, 0, 0, 0, 2)
    assert completion_analysis(OBSERVED, min_visibility=0.0).observed.count == 4


def test_predicted_masks_against_complete_footprints():
    complete = np.zeros((2, 4, 6), bool)
    complete[0, 0:2, 0:4] = True  # 8 cells
    complete[1, 3, 0:4] = True  # 4 cells
    pred = np.zeros((2, 4, 6), bool)
    pred[0, 0:2, 0:2] = True  # half of footprint 0
    pred[1, 0:2, 4:6] = True  # touches nothing: footprint 1 stays unmatched
    rows = predicted_rows("s0", ["a", "c"], complete, pred)
    assert [(r.observed_area, r.complete_area) for r in rows] == [(4.0, 8.0), (0.0, 4.0)]
    report = completion_analysis(OBSERVED, rows)
    assert report.best_predicted == {"a": 0.5, "c": 0.0}
    # Summarised over the instances the observed analysis kept (a, c, d); d has no prediction.
    assert report.predicted.count == 3
    assert report.predicted.mean == pytest.approx(0.5 / 3)


def test_empty_input():
    report = completion_analysis([])
    assert report.observed.count == 0
    assert np.isnan(report.observed.mean)
    assert predicted_rows("s", [], np.zeros((0, 2, 2), bool), np.zeros((0, 2, 2), bool)) == []


def test_accepts_rows_of_another_type():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class LoaderRow:  # the shape of the SemanticKITTI loader's rows: extra fields are fine
        key: str
        scan: str
        num_points: int
        observed_area: float
        complete_area: float
        ratio: float

    rows = [LoaderRow("k", "s0", 12, 3.0, 6.0, 0.5), LoaderRow("k", "s1", 20, 4.5, 6.0, 0.75)]
    assert completion_analysis(rows).observed.mean == pytest.approx(0.75)
