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
* Box ``(x, y, length, width, heading)`` (``box_fit``; our reading, §3.5 names no box fit): with
  ``"soft_moments"`` (the default) the mask's second moments (`moment_boxes`): the heading is the
  principal axis of its cells weighted by their mask probabilities, the centre and the sides come
  from the spread of its cells along and across that axis; ``"moments"`` weighs every cell alike;
  ``"hull"`` is the minimum-area rectangle of the mask's cell corners
  (`cowin.geometry.hulls_min_area_rects` of their hull). On a few cells of 0.4 m the hull's
  rectangle can only take the staircase's edge angles (0, 26.6, 45 degrees) and overshoots each
  side by a fraction of a cell; on the seed-1 scenes where the default was chosen
  (`python -m experiments.results boxfit`, docs/results/boxfit_world_2h.json) the shipped
  model's KITTI BEV AP at 0.7 (R40, moderate) is 2.1 with the hull, 15.7 with either moment fit,
  and the soft fit is ahead at 0.5 (46.0 against 44.2). Length runs along the longer side. A
  rectangle fixes the heading only up to 180 degrees; we point it towards the half of the box
  holding the mask's centre of mass when that centroid lies more than ``heading_margin`` x length
  from the centre of the least rectangle at that heading that covers the mask (a partly seen or
  tapered mask), and otherwise keep the direction with a non-negative x component (towards +x,
  the forward direction of most vehicles in a forward-looking ROI). A symmetric mask therefore
  keeps a 180-degree ambiguity: AP is unaffected, Waymo's mAPH pays for it.
* Components (``components="largest"``, the default; our reading, not in the paper): a vehicle's
  footprint is one connected region, so a kept query's binary mask keeps only its 8-connected
  component of largest probability mass (before NMS and the score); an under-trained query often
  spreads over several vehicles, and the hull of all its pieces then covers none of them.
  ``"all"`` keeps the mask as predicted (the paper's literal reading).
* Smallest mask (``min_mask_area``, m2; our reading, not in the paper): a kept query whose binary
  mask (after the component rule) covers less ground is dropped before the score and NMS. The
  targets are whole vehicle footprints (KITTI's boxes), so no vehicle's mask is a cell or two;
  such specks are what an under-trained model scores on clutter and ground. The default, 3 m2,
  was chosen on the seed-1 scenes (`python -m experiments.results minarea`,
  docs/results/minarea_world_2h.json): with the shipped model it has the best KITTI BEV AP at 0.5
  of 0, 1, 2, 3 and 4 m2 (48.7 against 46.0 keeping every mask; mask AP50 39.7 against 37.3 on
  the folder's val half), and no kept mask that matches a vehicle is smaller (the smallest,
  3.04 m2); 4 m2 gains mask AP but drops 12 of the 169 matched masks. ``0`` keeps every mask
  (the paper's literal reading).
* Footprint: the convex hull of the mask cells' corners (``footprint="hull"``) or the box's four
  corners (``footprint="box"``), metres, counter-clockwise.

Masks are needed only for the queries above tau, so everything after the class scores runs on
those D queries: `postprocess` slices them out of dense ``(Q, Y, X)`` logits (an exported graph's
output), `postprocess_embeddings` forms only their D mask products from the decoder's embeddings
(inference's path: D is a few of the Q = 100). Both share `_detections`, so they agree as far as
the mask logits do (`cowin.decoder.heads.kept_mask_logits`).

The D masks' logits go to the CPU once, and everything after runs on each mask's crop, the rows
and columns its cells span (a vehicle is a few dozen of the grid's tens of thousands of cells):
the sigmoid, the threshold and the components (`mask_crops`), the NMS IoU as a sparse product of
the crops' cells (`crop_iou`), the hull on the lattice of cell corners in integers and the boxes
in one vectorised pass (`_geometry`): the same detections as on whole-grid masks, in a fraction
of the time (`benchmarks/bench_decode.py` compares the two).
"""

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import torch
from jaxtyping import Bool, Float, Int
from scipy import ndimage, sparse
from torch import Tensor

from cowin.decoder.heads import kept_mask_logits
from cowin.errors import ConfigError
from cowin.geometry import BevGrid, bev_corners, hulls_min_area_rects, lattice_hull
from cowin.records import FrameRecord
from cowin.structures import Predictions

Footprint = Literal["hull", "box"]
Components = Literal["all", "largest"]
BoxFit = Literal["hull", "moments", "soft_moments"]
EIGHT_NEIGHBOURS = np.ones((3, 3), dtype=bool)  # a rotated vehicle's cells touch at corners
LOGIT_SLACK = 1e-3  # `mask_crops`: far above the sigmoid's rounding, far below any logit scale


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
    box_fit: BoxFit = "soft_moments"  # our reading (module docstring): chosen on seed-1 scenes
    min_mask_area: float = 3.0  # m2; our reading (module docstring): chosen on seed-1 scenes

    def __post_init__(self) -> None:
        if not self.min_mask_area >= 0.0:
            raise ConfigError(
                f"postprocess.min_mask_area must be >= 0 m2, got {self.min_mask_area}"
            )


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


def greedy_nms(
    iou: Float[np.ndarray, "D D"], scores: Float[np.ndarray, " D"], iou_threshold: float
) -> Int[np.ndarray, " _"]:
    """Indices kept by greedy NMS given the pairwise IoU, in decreasing score order."""
    order = np.argsort(-scores, kind="stable")
    suppressed = np.zeros(len(order), dtype=bool)
    kept = []
    for i in order:  # over detections, never over cells
        if suppressed[i]:
            continue
        kept.append(i)
        suppressed |= iou[i] > iou_threshold
    return np.asarray(kept, dtype=np.int64)


@dataclass(frozen=True)
class MaskCrop:
    """One query's binary mask and mask probabilities on a crop of the grid that holds all of
    its cells: a vehicle spans a few dozen of the grid's tens of thousands of cells."""

    row0: int
    col0: int
    mask: Bool[np.ndarray, "h w"]
    probs: Float[np.ndarray, "h w"]

    def cells(self) -> tuple[Int[np.ndarray, " C"], Int[np.ndarray, " C"]]:
        """The grid rows and columns of the mask's cells."""
        rows, cols = np.nonzero(self.mask)
        return rows + self.row0, cols + self.col0

    def row_ends(
        self,
    ) -> tuple[Int[np.ndarray, " R"], Int[np.ndarray, " R"], Int[np.ndarray, " R"]]:
        """Each grid row the mask touches, with the first and the last column it covers there."""
        inside = np.flatnonzero(self.mask.any(axis=1))
        rows = self.mask[inside]
        first = rows.argmax(axis=1)
        last = rows.shape[1] - 1 - rows[:, ::-1].argmax(axis=1)
        return inside + self.row0, first + self.col0, last + self.col0

    def paste(self, out: Bool[np.ndarray, "Y X"]) -> None:
        """Writes the mask into the whole grid ``out``."""
        height, width = self.mask.shape
        out[self.row0 : self.row0 + height, self.col0 : self.col0 + width] = self.mask


def _logit(probability: float) -> float:
    return float(torch.logit(torch.tensor(probability, dtype=torch.float64)))


def mask_crops(
    mask_logits: Float[Tensor, "D Y X"], mask_threshold: float, components: Components
) -> list[MaskCrop | None]:
    """Each mask ``sigmoid(logits) > mask_threshold`` on its crop (``None`` when empty), reduced
    to its heaviest 8-connected piece with ``components="largest"``.

    The crop is found on the logits (one comparison over the grid, no sigmoid): every cell within
    ``LOGIT_SLACK`` of the threshold's logit is inside it, so no rounding of the sigmoid can put
    a mask cell outside; the sigmoid and the exact threshold then run on the crop alone.
    """
    logits = mask_logits.detach().float().cpu()  # (D, Y, X): the geometry runs on the CPU
    near = (logits > _logit(mask_threshold) - LOGIT_SLACK).numpy()  # a superset of the masks
    rows_near, cols_near = (
        near.any(axis=2),
        near.any(axis=1),
    )  # (D, Y), (D, X): numpy's any, faster
    crops: list[MaskCrop | None] = []
    for d in range(len(logits)):
        rows, cols = np.flatnonzero(rows_near[d]), np.flatnonzero(cols_near[d])
        if len(rows) == 0:
            crops.append(None)
            continue
        row0, col0 = int(rows[0]), int(cols[0])
        probs = logits[d, row0 : rows[-1] + 1, col0 : cols[-1] + 1].sigmoid().numpy()
        mask = probs > mask_threshold
        if components == "largest":  # before the score and NMS (module docstring)
            mask = largest_component(mask, probs)
        crops.append(MaskCrop(row0, col0, mask, probs) if mask.any() else None)
    return crops


def without_specks(crops: list[MaskCrop | None], min_cells: float) -> list[MaskCrop | None]:
    """``crops`` with each mask of fewer than ``min_cells`` cells made ``None`` (dropped)."""
    if min_cells <= 0:
        return crops
    return [c if c is not None and c.mask.sum() >= min_cells - 1e-9 else None for c in crops]


def largest_component(
    mask: Bool[np.ndarray, "h w"], probs: Float[np.ndarray, "h w"]
) -> Bool[np.ndarray, "h w"]:
    """``mask`` reduced to its 8-connected component of largest probability mass."""
    regions, count = ndimage.label(mask, structure=EIGHT_NEIGHBOURS)
    if count <= 1:
        return mask
    mass = np.bincount(regions.ravel(), weights=probs.ravel(), minlength=count + 1)[1:]
    return regions == 1 + int(np.argmax(mass))


def crop_iou(crops: list[MaskCrop], shape: tuple[int, int]) -> Float[np.ndarray, "D D"]:
    """Pairwise mask IoU of crops on a grid of ``shape``: the shared cells are a sparse product
    (D masks of a few dozen cells each), not one over D x Y x X dense cells."""
    nx = shape[1]
    flat = [rows * nx + cols for rows, cols in (crop.cells() for crop in crops)]
    owner = np.repeat(np.arange(len(crops)), [len(cells) for cells in flat])
    cells = np.concatenate(flat) if flat else np.zeros(0, dtype=np.int64)
    incidence = sparse.csr_matrix(
        (np.ones(len(cells), dtype=np.int64), (owner, cells)), shape=(len(crops), shape[0] * nx)
    )
    inter = (incidence @ incidence.T).toarray().astype(np.float64)  # (D, D) shared cells
    area = np.diag(inter)
    return inter / np.maximum(area[:, None] + area[None, :] - inter, 1.0)


def mask_nms(
    crops: list[MaskCrop],
    scores: Float[np.ndarray, " D"],
    iou_threshold: float,
    shape: tuple[int, int],
) -> Int[np.ndarray, " _"]:
    """Indices of the masks kept by greedy NMS on mask IoU, in decreasing score order."""
    return greedy_nms(crop_iou(crops, shape), scores, iou_threshold)


def _geometry(
    grid: BevGrid, crops: list[MaskCrop], footprint: Footprint, margin: float, box_fit: BoxFit
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Each mask's box and footprint; the hull is the footprint and, with ``box_fit="hull"``, the
    rectangle's input too.

    The hull of a mask's cells is the hull of the outer corners of each row's first and last cell
    (every other corner in the row lies between those), found on the lattice of cell corners in
    integers (`lattice_hull`) and then put in metres: one float per lattice corner."""
    origin = np.array([grid.x_range[0], grid.y_range[0]])
    hulls, centres = [], []
    for crop in crops:
        rows, first, last = crop.row_ends()
        corners_x = np.concatenate([first, first, last + 1, last + 1])
        corners_y = np.concatenate([rows, rows + 1, rows, rows + 1])
        hulls.append(
            origin + lattice_hull(np.stack([corners_x, corners_y], axis=1)) * grid.cell_size
        )
        centres.append(grid.centre_of(np.stack(crop.cells(), axis=1)))  # (C, 2) metres
    centroids = np.array([cells.mean(axis=0) for cells in centres]).reshape(-1, 2)  # (D, 2)
    if box_fit == "hull":
        boxes = hulls_min_area_rects(hulls)  # (D, 5)
        directions = boxes
    else:
        weights = [crop.probs[crop.mask] if box_fit == "soft_moments" else None for crop in crops]
        boxes = moment_boxes(centres, centroids, weights, grid.cell_size)  # (D, 5)
        directions = covering_boxes(hulls, boxes[:, 4])  # the flip rule's box, as for "hull"
    for box, direction, centroid in zip(boxes, directions, centroids, strict=True):
        box[4] = heading_towards(centroid, direction, margin)
    polygons = list(bev_corners(boxes)) if footprint == "box" else hulls
    return boxes, polygons


def moment_boxes(
    centres: list[Float[np.ndarray, "_C 2"]],
    centroids: Float[np.ndarray, "D 2"],
    weights: list[Float[np.ndarray, " _C"] | None],
    cell_size: float,
) -> Float[np.ndarray, "D 5"]:
    """Each mask's box from the second moments of its cells' ``centres`` (``box_fit="moments"``).

    The heading is the principal axis of the cells' covariance (with ``weights``, each cell
    weighted by its mask probability, which carries where inside a border cell the edge runs:
    ``"soft_moments"``); the centre is the cells' mean (``centroids``) and the sides are
    ``sqrt(12 var + cell^2)`` along and across that axis: the side of the rectangle whose uniform
    spread has that variance, with the cell's own spread, so that a row of n cells gets n cell
    sides exactly and one cell a cell's square. The mask is the cells whose centres lie in the
    footprint (the targets' rule, `cowin.geometry.raster`), so the moments of a turned rectangle's
    cells match the rectangle's at any heading, where the least rectangle of their staircase hull
    can only take the staircase's edge angles (0, 26.6, 45 degrees on a few cells) and overshoots
    each side by up to a cell (tests/postprocess/test_detections.py measures both).
    """
    boxes = np.zeros((len(centres), 5))
    for d, (cells, weight) in enumerate(zip(centres, weights, strict=True)):
        w = np.ones(len(cells)) if weight is None else weight.astype(np.float64)
        offsets = cells - w @ cells / w.sum()
        cov = (offsets * w[:, None]).T @ offsets / w.sum()  # (2, 2)
        yaw = 0.5 * math.atan2(2.0 * cov[0, 1], cov[0, 0] - cov[1, 1])  # the major axis
        local = (cells - centroids[d]) @ _axes(yaw).T  # (C, 2): along, across
        boxes[d, :2] = centroids[d]
        boxes[d, 2:4] = np.sqrt(12.0 * (local**2).mean(axis=0) + cell_size**2)
        boxes[d, 4] = yaw
    return boxes


def covering_boxes(
    hulls: list[Float[np.ndarray, "_V 2"]], yaws: Float[np.ndarray, " D"]
) -> Float[np.ndarray, "D 5"]:
    """The least rectangle at each heading ``yaws[d]`` that covers ``hulls[d]``."""
    boxes = np.zeros((len(hulls), 5))
    for d, (hull, yaw) in enumerate(zip(hulls, yaws, strict=True)):
        axes = _axes(yaw)
        local = hull @ axes.T  # (V, 2)
        low, high = local.min(axis=0), local.max(axis=0)
        boxes[d, :2] = ((low + high) / 2) @ axes
        boxes[d, 2:4] = high - low
        boxes[d, 4] = yaw
    return boxes


def _axes(yaw: float) -> Float[np.ndarray, "2 2"]:
    """Rows: the unit vectors along and across heading ``yaw``."""
    return np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])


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
    crops = mask_crops(mask_logits, knobs.mask_threshold, knobs.components)
    crops = without_specks(crops, knobs.min_mask_area / grid.cell_size**2)
    index = np.asarray([d for d, crop in enumerate(crops) if crop is not None], dtype=np.int64)
    found = [crops[d] for d in index]  # an empty mask has no footprint
    scores = class_scores[kept].float().cpu().numpy()[index]
    if knobs.mask_score:  # the mean mask probability inside the binary mask
        scores = scores * np.asarray([crop.probs[crop.mask].mean() for crop in found], np.float32)
    order = mask_nms(found, scores, knobs.nms_iou, grid.shape)
    found = [found[i] for i in order]
    masks = np.zeros((len(found), *grid.shape), dtype=bool)
    for mask, crop in zip(masks, found, strict=True):
        crop.paste(mask)
    boxes, polygons = _geometry(grid, found, knobs.footprint, knobs.heading_margin, knobs.box_fit)
    return Detections(
        labels=labels[kept].cpu().numpy().astype(np.int64)[index[order]],
        scores=scores[order].astype(np.float64),
        masks=masks,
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
