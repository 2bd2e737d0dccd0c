"""Post-processing of the mask decoder's output into detections (paper §3.5).

``O = {(c_i, M_i) | max_k c_ik > tau}``: a query is kept when its highest probability over the K
real classes (softmax over K+1 logits, the last being "no object") exceeds ``score_threshold``;
duplicates are removed by mask-IoU NMS (greedy in score order, class-agnostic because two vehicles
cannot occupy the same ground); each kept mask gets an oriented box and a footprint polygon.

* Score: the class probability; with ``mask_score=True`` it is multiplied by the mean mask
  probability inside the binary mask (Mask2Former's instance score). The threshold tau is always
  applied to the class probability, as the paper writes it.
* Box ``(x, y, length, width, heading)``: `cowin.geometry.mask_min_area_rect` of the mask's cell
  corners, length along the longer side. The rectangle fixes the heading only up to 180 degrees; we
  point it towards the half of the box holding the mask's centre of mass when that centroid lies
  more than ``heading_margin`` x length from the box centre (a partly seen or tapered mask), and
  otherwise keep the direction with a non-negative x component (towards +x, the forward direction
  of most vehicles in a forward-looking ROI). A symmetric mask therefore keeps a 180-degree
  ambiguity: AP is unaffected, Waymo's mAPH pays for it.
* Footprint: the convex hull of the mask cells' corners (``footprint="hull"``) or the box's four
  corners (``footprint="box"``), metres, counter-clockwise.

Thresholding, NMS's IoU matrix (a matrix product of the flattened masks) and the score reductions
run on the logits' device; only the kept masks go to the CPU for the geometry.
"""

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from jaxtyping import Bool, Float, Int
from torch import Tensor

from cowin.eval.prediction_files import FrameRecord
from cowin.geometry import BevGrid, bev_corners, convex_hull, mask_cell_corners, mask_min_area_rect

Footprint = Literal["hull", "box"]


@dataclass(frozen=True, kw_only=True)
class PostprocessConfig:
    """The knobs of `postprocess` (same names as its keyword arguments)."""

    score_threshold: float = 0.5
    nms_iou: float = 0.5
    mask_threshold: float = 0.5
    mask_score: bool = False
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
    centroid = grid.centre_of(np.stack([rows, cols], axis=1)).mean(axis=0)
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


def _geometry(
    grid: BevGrid, masks: np.ndarray, footprint: Footprint, margin: float
) -> tuple[np.ndarray, list[np.ndarray]]:
    boxes, polygons = np.zeros((len(masks), 5)), []
    for d, mask in enumerate(masks):
        box = mask_min_area_rect(grid, mask)
        box[4] = resolve_heading(grid, mask, box, margin)
        boxes[d] = box
        polygon = (
            bev_corners(box[None])[0]
            if footprint == "box"
            else convex_hull(mask_cell_corners(grid, mask))
        )
        polygons.append(polygon)
    return boxes, polygons


def postprocess(
    class_logits: Float[Tensor, "Q K1"],
    mask_logits: Float[Tensor, "Q Y X"],
    grid: BevGrid,
    *,
    score_threshold: float = 0.5,
    nms_iou: float = 0.5,
    mask_threshold: float = 0.5,
    mask_score: bool = False,
    footprint: Footprint = "hull",
    heading_margin: float = 0.05,
) -> Detections:
    """Detections of one frame from its query logits (class logits include "no object" last)."""
    if tuple(mask_logits.shape[1:]) != grid.shape:
        raise ValueError(
            f"mask logits {tuple(mask_logits.shape[1:])} do not match grid {grid.shape}"
        )
    with torch.no_grad():
        probs = class_logits.float().softmax(dim=-1)[:, :-1]  # drop the no-object class
        class_scores, labels = probs.max(dim=-1)
        mask_probs = mask_logits.float().sigmoid()
        masks = mask_probs > mask_threshold
        cells = masks.flatten(1).sum(dim=1)
        keep = (class_scores > score_threshold) & (cells > 0)  # an empty mask has no footprint
        scores = class_scores
        if mask_score:
            inside = (mask_probs * masks).flatten(1).sum(dim=1) / cells.clamp(min=1)
            scores = class_scores * inside
        index = torch.nonzero(keep).flatten()
        index = index[mask_nms(masks[index], scores[index], nms_iou)]
        masks_np = masks[index].cpu().numpy()
        boxes, polygons = _geometry(grid, masks_np, footprint, heading_margin)
        return Detections(
            labels=labels[index].cpu().numpy().astype(np.int64),
            scores=scores[index].cpu().numpy().astype(np.float64),
            masks=masks_np,
            boxes=boxes,
            polygons=polygons,
        )
