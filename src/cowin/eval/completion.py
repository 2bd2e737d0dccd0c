"""Boundary-completion analysis (paper §3.3 "Boundary Completion").

For every instance and every scan, the ratio ``observed area / complete area`` of its BEV mask;
per instance only the best (maximum) ratio over all scans is kept: "the scan with the greatest
visibility for that instance". Instances whose best observed ratio stays below
``min_visibility`` (default 0.1, i.e. never more than a tenth of the footprint seen; the paper's
threshold is not given) are excluded. The same statistic is computed for predicted masks: per
scan, ``|pred ∩ complete| / |complete|`` with the prediction matched to the complete footprint by
maximum IoU (Hungarian; an unmatched footprint scores 0), summarised over the instances retained by
the observed analysis, so that both numbers describe the same set of objects.

Inputs are neutral rows (instance key, scan, observed area, complete area): `CompletionRow`, or
any object with those attributes (`CompletionRowLike`; e.g. the SemanticKITTI loader's
``cowin.data.completion_cache.CompletionRow``). Areas may be m² or cells, as long as both use the
same unit; keys must be unique over everything passed in (prefix them with the sequence). Ratios
above 1 (an observed polygon reaching past the complete one) are kept in the statistics and fall
into the last histogram bin. Pure numpy.
"""

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from jaxtyping import Bool, Float
from scipy.optimize import linear_sum_assignment

DEFAULT_MIN_VISIBILITY = 0.1
HISTOGRAM_EDGES: tuple[float, ...] = tuple(np.linspace(0.0, 1.0, 11).tolist())


@runtime_checkable
class CompletionRowLike(Protocol):
    """What the analysis reads from a row."""

    @property
    def key(self) -> str: ...
    @property
    def scan(self) -> str: ...
    @property
    def observed_area(self) -> float: ...
    @property
    def complete_area(self) -> float: ...


@dataclass(frozen=True, kw_only=True)
class CompletionRow:
    """One instance seen in one scan: its observed and its complete footprint area."""

    key: str
    scan: str
    observed_area: float
    complete_area: float


@dataclass(frozen=True, kw_only=True)
class CompletionSummary:
    """Statistics of the per-instance best ratios of the retained instances."""

    count: int
    excluded: int
    mean: float
    median: float
    q1: float
    q3: float
    minimum: float
    maximum: float
    histogram_edges: tuple[float, ...]
    histogram_counts: tuple[int, ...]


@dataclass(frozen=True, kw_only=True)
class CompletionReport:
    """The observed-mask analysis and, where predictions were given, the predicted-mask one."""

    min_visibility: float
    observed: CompletionSummary
    predicted: CompletionSummary | None
    best_observed: dict[str, float]
    best_predicted: dict[str, float] | None


def best_ratios(rows: Iterable[CompletionRowLike]) -> dict[str, float]:
    """The maximum ``observed / complete`` over the scans of each instance (0 if complete is 0)."""
    best: dict[str, float] = {}
    for row in rows:
        ratio = row.observed_area / row.complete_area if row.complete_area > 0 else 0.0
        best[row.key] = max(best.get(row.key, 0.0), ratio)
    return best


def summarise(ratios: Sequence[float], excluded: int = 0) -> CompletionSummary:
    """Mean, median, quartiles, extremes and a 10-bin histogram over [0, 1] (last bin takes > 1)."""
    values = np.asarray(ratios, dtype=np.float64)
    counts = np.histogram(np.clip(values, 0.0, 1.0), bins=np.asarray(HISTOGRAM_EDGES))[0]
    if values.size == 0:
        nan = float("nan")
        return CompletionSummary(
            count=0,
            excluded=excluded,
            mean=nan,
            median=nan,
            q1=nan,
            q3=nan,
            minimum=nan,
            maximum=nan,
            histogram_edges=HISTOGRAM_EDGES,
            histogram_counts=tuple(int(c) for c in counts),
        )
    q1, median, q3 = np.quantile(values, [0.25, 0.5, 0.75])
    return CompletionSummary(
        count=int(values.size),
        excluded=excluded,
        mean=float(values.mean()),
        median=float(median),
        q1=float(q1),
        q3=float(q3),
        minimum=float(values.min()),
        maximum=float(values.max()),
        histogram_edges=HISTOGRAM_EDGES,
        histogram_counts=tuple(int(c) for c in counts),
    )


def completion_analysis(
    observed_rows: Iterable[CompletionRowLike],
    predicted_rows: Iterable[CompletionRowLike] | None = None,
    *,
    min_visibility: float = DEFAULT_MIN_VISIBILITY,
) -> CompletionReport:
    """Best-case visibility per instance, for observed and (optionally) predicted masks."""
    best_observed = best_ratios(observed_rows)
    kept = sorted(key for key, ratio in best_observed.items() if ratio >= min_visibility)
    excluded = len(best_observed) - len(kept)
    observed = summarise([best_observed[key] for key in kept], excluded)
    if predicted_rows is None:
        return CompletionReport(
            min_visibility=min_visibility,
            observed=observed,
            predicted=None,
            best_observed=best_observed,
            best_predicted=None,
        )
    best_predicted = best_ratios(predicted_rows)
    predicted = summarise([best_predicted.get(key, 0.0) for key in kept], excluded)
    return CompletionReport(
        min_visibility=min_visibility,
        observed=observed,
        predicted=predicted,
        best_observed=best_observed,
        best_predicted=best_predicted,
    )


def predicted_rows(
    scan: str,
    instance_keys: Sequence[str],
    complete_masks: Bool[np.ndarray, "M Y X"],
    pred_masks: Bool[np.ndarray, "_ Y X"],
) -> list[CompletionRow]:
    """Rows ``(key, scan, |pred ∩ complete|, |complete|)`` with each complete footprint matched to
    one predicted mask by maximum-IoU assignment (areas in cells)."""
    inter, iou = _overlaps(complete_masks, pred_masks)
    rows, cols = _assign(iou)
    matched = np.zeros(len(complete_masks))
    matched[rows] = inter[rows, cols]
    areas = complete_masks.sum(axis=(1, 2))
    return [
        CompletionRow(
            key=key, scan=scan, observed_area=float(matched[m]), complete_area=float(areas[m])
        )
        for m, key in enumerate(instance_keys)
    ]


def _overlaps(
    complete_masks: Bool[np.ndarray, "M Y X"], pred_masks: Bool[np.ndarray, "D Y X"]
) -> tuple[Float[np.ndarray, "M D"], Float[np.ndarray, "M D"]]:
    """Shared cells and IoU of every footprint/prediction pair."""
    cells = complete_masks.shape[1] * complete_masks.shape[2]  # an empty stack has no -1 size
    complete = complete_masks.reshape(len(complete_masks), cells).astype(np.float64)  # (M, YX)
    pred = pred_masks.reshape(len(pred_masks), cells).astype(np.float64)  # (D, YX)
    inter = complete @ pred.T  # (M, D)
    union = complete.sum(1)[:, None] + pred.sum(1)[None, :] - inter
    return inter, np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def _assign(iou: Float[np.ndarray, "M D"]) -> tuple[np.ndarray, np.ndarray]:
    """Maximum-IoU one-to-one assignment; pairs that do not overlap are dropped."""
    if not iou.size:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    rows, cols = linear_sum_assignment(iou, maximize=True)
    keep = iou[rows, cols] > 0
    return rows[keep], cols[keep]


def footprint_ious(
    complete_masks: Bool[np.ndarray, "M Y X"], pred_masks: Bool[np.ndarray, "D Y X"]
) -> Float[np.ndarray, " M"]:
    """IoU of each complete footprint with its predicted mask (maximum-IoU assignment; 0 when
    no prediction is assigned to it)."""
    _, iou = _overlaps(complete_masks, pred_masks)
    rows, cols = _assign(iou)
    matched = np.zeros(len(complete_masks))
    matched[rows] = iou[rows, cols]
    return matched


@dataclass(frozen=True, kw_only=True)
class VisibilityBin:
    """The vehicles whose visible fraction lies in ``[low, high)``, and how well they are
    completed."""

    low: float
    high: float
    count: int
    mean_iou: float  # NaN for an empty bin
    median_iou: float
    share_iou_80: float  # fraction of the bin's vehicles predicted with IoU >= 0.8


def iou_by_visibility(
    visibility: Float[np.ndarray, " K"],
    iou: Float[np.ndarray, " K"],
    edges: Sequence[float] = HISTOGRAM_EDGES,
) -> list[VisibilityBin]:
    """Footprint IoU against the visible fraction, in bins (§3.3 claim; the last bin takes >= 1)."""
    visibility = np.clip(np.asarray(visibility, dtype=np.float64), edges[0], edges[-1])
    iou = np.asarray(iou, dtype=np.float64)
    index = np.clip(np.searchsorted(edges, visibility, side="right") - 1, 0, len(edges) - 2)
    bins = []
    for b, (low, high) in enumerate(itertools.pairwise(edges)):
        values = iou[index == b]
        empty = values.size == 0
        bins.append(
            VisibilityBin(
                low=round(float(low), 9),  # linspace's 0.30000000000000004 -> 0.3
                high=round(float(high), 9),
                count=int(values.size),
                mean_iou=float("nan") if empty else float(values.mean()),
                median_iou=float("nan") if empty else float(np.median(values)),
                share_iou_80=float("nan") if empty else float((values >= 0.8).mean()),
            )
        )
    return bins
