"""Post-processing of the mask decoder's output into detections (paper §3.5).

``O = {(c_i, M_i) | max_k c_ik > tau}``: a query is kept when its highest probability over the K
real classes (softmax over K+1 logits, the last being "no object") exceeds ``score_threshold``;
duplicates are removed by mask-IoU NMS (greedy in score order, class-agnostic because two vehicles
cannot occupy the same ground); each kept mask gets an oriented box and a footprint polygon.

* Score (the ranking that AP sees; the paper defines only the keep rule): with ``mask_score=True``
  (the default) the class probability times the mean mask probability inside the binary mask
  (Mask2Former's instance score); with ``False`` the class probability alone. The threshold tau is
  always applied to the class probability, as the paper writes it. On held-out synthetic scenes of
  an under-trained model (docs/results.md), the class probabilities of nearly all kept queries sit
  at 0.95-0.97 and do not rank them; the mask term does.
* Box ``(x, y, length, width, heading)``: `cowin.geometry.mask_min_area_rect` of the mask's cell
  corners, length along the longer side. The rectangle fixes the heading only up to 180 degrees; we
  point it towards the half of the box holding the mask's centre of mass when that centroid lies
  more than ``heading_margin`` x length from the box centre (a partly seen or tapered mask), and
  otherwise keep the direction with a non-negative x component (towards +x, the forward direction
  of most vehicles in a forward-looking ROI). A symmetric mask therefore keeps a 180-degree
  ambiguity: AP is unaffected, Waymo's mAPH pays for it.
* Components (``components="largest"``, the default; our reading, not in the paper): a vehicle's
  footprint is one connected region, so a kept query's binary mask keeps only its 8-connected
  component of largest probability mass (before NMS and the score); an under-trained query often
  spreads over several vehicles, and the hull of all its pieces then covers none of them.
  ``"all"`` keeps the mask as predicted (the paper's literal reading).
* Footprint: the convex hull of the mask cells' corners (``footprint="hull"``) or the box's four
  corners (``footprint="box"``), metres, counter-clockwise.

Masks are needed only for the queries above tau, so everything after the class scores runs on
those D queries: `postprocess` slices them out of dense ``(Q, Y, X)`` logits (an exported graph's
output), `postprocess_embeddings` forms only their D mask products from the decoder's embeddings
(inference's path: D is a few of the Q = 100). Both share `_detections`, so they agree as far as
the mask logits do (`cowin.decoder.heads.kept_mask_logits`).

Thresholding, NMS's IoU matrix (a matrix product of the flattened masks) and the score reductions
run on the logits' device; only the kept masks go to the CPU for the geometry.
"""

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import torch
from jaxtyping import Bool, Float, Int
from scipy import ndimage
from torch import Tensor

from cowin.decoder.heads import kept_mask_logits
from cowin.eval.prediction_files import FrameRecord
from cowin.geometry import BevGrid, bev_corners, cell_corners, convex_hull, hull_min_area_rect
from cowin.structures import Predictions

Footprint = Literal["hull", "box"]
Components = Literal["all", "largest"]
EIGHT_NEIGHBOURS = np.ones((3, 3), dtype=bool)  # a rotated vehicle's cells touch at corners


@dataclass(frozen=True, kw_only=True)
class PostprocessConfig:
    """The knobs of `postprocess` (its ``config``; each one also a keyword override there)."""

    score_threshold: float = 0.5
    nms_iou: float = 0.5
    mask_threshold: float = 0.5
    mask_score: bool = True  # Mask2Former's instance score; the paper names no ranking score
    components: Components = "largest"  # our reading (module docstring); "all": as predicted
    footprint: Footprint = "hull"
    heading_margin: float = 0.05


@dataclass(frozen=True, kw_only=True)
class Detections:
    """Kept detections of one frame, sorted by decreasing score (numpy, CPU)."""

    labels: Int[np.ndarray, " D"]
    scores: Float[np.ndarray, " D"]
    masks: Bool[np.ndarray, "D Y X"]
    boxes: Float[np.ndarray, "D 5"]  # (x, y, length, width, heading), metres / radians
    polygons: list[np.ndarray]  # D footprints, each (V, 2) metres

    def to_record(self, frame_id: str, class_names: tuple[str, ...]) -> FrameRecord:
        """The frame in the prediction-file format (heights unknown: z, dz are NaN)."""
        count = len(self.labels)
        boxes = np.full((count, 7), np.nan)
        boxes[:, [0, 1, 3, 4, 6]] = self.boxes
        return FrameRecord(
            frame_id=frame_id,
            class_names=class_names,
            labels=self.labels,
            scores=self.scores,
            boxes=boxes,
            masks=self.masks,
        )


def resolve_heading(
    grid: BevGrid, mask: Bool[np.ndarray, "Y X"], box: Float[np.ndarray, " 5"], margin: float
) -> float:
    """``box``'s heading (the rectangle's yaw in [-pi/2, pi/2)) turned towards the mask's mass."""
    rows, cols = np.nonzero(mask)
    return heading_towards(grid.centre_of(np.stack([rows, cols], axis=1)).mean(axis=0), box, margin)


def heading_towards(
    centroid: Float[np.ndarray, " 2"], box: Float[np.ndarray, " 5"], margin: float
) -> float:
    """`resolve_heading` given the mask's centre of mass (metres)."""
    yaw = float(box[4])
    offset = (centroid[0] - box[0]) * math.cos(yaw) + (centroid[1] - box[1]) * math.sin(yaw)
    if offset < -margin * float(box[2]):
        yaw += math.pi
    return (yaw + math.pi) % (2 * math.pi) - math.pi


def mask_nms(
    masks: Bool[Tensor, "D Y X"], scores: Float[Tensor, " D"], iou_threshold: float
) -> Int[Tensor, " _"]:
    """Indices of the masks kept by greedy NMS on mask IoU, in decreasing score order."""
    order = torch.argsort(scores, descending=True, stable=True)
    flat = masks[order].flatten(1).to(torch.float32)  # (D, Y*X)
    inter = flat @ flat.T  # (D, D) shared cells
    area = flat.sum(dim=1)
    iou = (inter / (area[:, None] + area[None, :] - inter).clamp(min=1.0)).cpu()
    suppressed = torch.zeros(len(order), dtype=torch.bool)
    kept = []
    for i in range(len(order)):  # over detections, never over cells
        if suppressed[i]:
            continue
        kept.append(i)
        suppressed |= iou[i] > iou_threshold
    return order[torch.tensor(kept, dtype=torch.long, device=order.device)]


def bounding_slices(mask: Bool[np.ndarray, "Y X"]) -> tuple[slice, slice] | None:
    """The rows and columns spanned by a mask's cells (``None`` when it is empty): components
    are labelled on this crop, a vehicle's few cells instead of the whole grid."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return None
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def largest_components(
    masks: Bool[Tensor, "D Y X"], mask_probs: Float[Tensor, "D Y X"]
) -> Bool[Tensor, "D Y X"]:
    """Each mask reduced to its 8-connected component of largest probability mass."""
    out = np.zeros(masks.shape, dtype=bool)
    masks_np, probs_np = masks.cpu().numpy(), mask_probs.float().cpu().numpy()
    for d, (mask, probs) in enumerate(zip(masks_np, probs_np, strict=True)):
        crop = bounding_slices(mask)
        if crop is None:
            continue
        regions, count = ndimage.label(mask[crop], structure=EIGHT_NEIGHBOURS)
        mass = ndimage.sum_labels(probs[crop], regions, index=np.arange(1, count + 1))
        out[d][crop] = regions == 1 + int(np.argmax(mass))
    return torch.from_numpy(out).to(masks.device)


def _geometry(
    grid: BevGrid, masks: np.ndarray, footprint: Footprint, margin: float
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Each mask's box and footprint; its cells are listed once and their hull computed once
    (the hull is the footprint and the rectangle's input alike)."""
    boxes, polygons = np.zeros((len(masks), 5)), []
    for d, mask in enumerate(masks):
        rows, cols = np.nonzero(mask)
        hull = convex_hull(cell_corners(grid, rows, cols))
        box = hull_min_area_rect(hull)
        centroid = grid.centre_of(np.stack([rows, cols], axis=1)).mean(axis=0)
        box[4] = heading_towards(centroid, box, margin)
        boxes[d] = box
        polygons.append(bev_corners(box[None])[0] if footprint == "box" else hull)
    return boxes, polygons


def query_scores(
    class_logits: Float[Tensor, "Q K1"],
) -> tuple[Float[Tensor, " Q"], Int[Tensor, " Q"]]:
    """Each query's highest probability over the K real classes, and that class."""
    probs = class_logits.float().softmax(dim=-1)[:, :-1]  # drop the no-object class
    return probs.max(dim=-1)


def kept_queries(class_scores: Float[Tensor, " Q"], score_threshold: float) -> Int[Tensor, " D"]:
    """§3.5's ``max_k c_ik > tau``: the queries whose masks are needed, in increasing order."""
    return torch.nonzero(class_scores > score_threshold).flatten()


def _detections(
    grid: BevGrid,
    class_scores: Float[Tensor, " Q"],
    labels: Int[Tensor, " Q"],
    kept: Int[Tensor, " D"],
    mask_logits: Float[Tensor, "D Y X"],
    knobs: PostprocessConfig,
) -> Detections:
    """The detections among the ``kept`` queries, given the mask logits of those queries only."""
    mask_probs = mask_logits.float().sigmoid()
    masks = mask_probs > knobs.mask_threshold
    if knobs.components == "largest":  # before the score and NMS (module docstring)
        masks = largest_components(masks, mask_probs)
    flat = masks.flatten(1).to(torch.float32)  # (D, Y*X): float sums are ~3x faster than bool
    cells = flat.sum(dim=1)
    scores = class_scores[kept]
    if knobs.mask_score:
        inside = (mask_probs.flatten(1) * flat).sum(dim=1) / cells.clamp(min=1)
        scores = scores * inside
    index = torch.nonzero(cells > 0).flatten()  # an empty mask has no footprint
    index = index[mask_nms(masks[index], scores[index], knobs.nms_iou)]
    masks_np = masks[index].cpu().numpy()
    boxes, polygons = _geometry(grid, masks_np, knobs.footprint, knobs.heading_margin)
    return Detections(
        labels=labels[kept][index].cpu().numpy().astype(np.int64),
        scores=scores[index].cpu().numpy().astype(np.float64),
        masks=masks_np,
        boxes=boxes,
        polygons=polygons,
    )


def knobs_of(
    config: PostprocessConfig | None, overrides: dict[str, float | bool | str]
) -> PostprocessConfig:
    """``config`` (or the defaults) with ``overrides``; an unknown knob is a `TypeError`."""
    return replace(config or PostprocessConfig(), **overrides)


def _check_grid(mask_shape: tuple[int, ...], grid: BevGrid) -> None:
    if tuple(mask_shape) != grid.shape:
        raise ValueError(f"mask logits {tuple(mask_shape)} do not match grid {grid.shape}")


def postprocess(
    class_logits: Float[Tensor, "Q K1"],
    mask_logits: Float[Tensor, "Q Y X"],
    grid: BevGrid,
    config: PostprocessConfig | None = None,
    **overrides: float | bool | str,
) -> Detections:
    """Detections of one frame from its query logits (class logits include "no object" last).

    The knobs are ``config`` (default: `PostprocessConfig`'s defaults) with ``overrides`` by
    name, e.g. ``postprocess(c, m, grid, score_threshold=0.3)``.
    """
    _check_grid(mask_logits.shape[1:], grid)
    knobs = knobs_of(config, overrides)
    with torch.no_grad():
        class_scores, labels = query_scores(class_logits)
        kept = kept_queries(class_scores, knobs.score_threshold)
        return _detections(grid, class_scores, labels, kept, mask_logits[kept], knobs)


def postprocess_embeddings(
    class_logits: Float[Tensor, "Q K1"],
    mask_embedding: Float[Tensor, "Q E"],
    pixel_embedding: Float[Tensor, "E Y X"],
    grid: BevGrid,
    config: PostprocessConfig | None = None,
    **overrides: float | bool | str,
) -> Detections:
    """`postprocess` of the masks ``mask_embedding . pixel_embedding``, formed for the kept
    queries only: the class scores first, then the mask product of the D queries above the
    threshold instead of all Q (inference's path; the same detections, see `kept_mask_logits`)."""
    _check_grid(pixel_embedding.shape[1:], grid)
    knobs = knobs_of(config, overrides)
    with torch.no_grad():
        class_scores, labels = query_scores(class_logits)
        kept = kept_queries(class_scores, knobs.score_threshold)
        mask_logits = kept_mask_logits(mask_embedding, pixel_embedding, kept)  # (D, Y, X)
        return _detections(grid, class_scores, labels, kept, mask_logits, knobs)


def postprocess_sample(
    outputs: Predictions, b: int, grid: BevGrid, config: PostprocessConfig | None = None
) -> Detections:
    """Sample ``b`` of a batch's network outputs through `postprocess_embeddings` (inference's
    and validation's path: the kept queries' masks only)."""
    return postprocess_embeddings(
        outputs.class_logits[b], outputs.mask_embedding[b], outputs.pixel_embedding[b], grid, config
    )
