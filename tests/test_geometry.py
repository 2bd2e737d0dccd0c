"""Geometry: the BEV grid, the footprint rule, rasterising, exact rotated IoU, oriented boxes."""

import numpy as np
import pytest
from shapely.geometry import Polygon

from cowin.errors import ConfigError
from cowin.geometry import (
    BevGrid,
    GridConfig,
    Roi,
    bev_corners,
    bev_intersection,
    bev_iou,
    box_corners_3d,
    convex_hull,
    iou_3d,
    mask_min_area_rect,
    min_area_rect,
    points_in_box,
    points_in_boxes,
    points_in_polygon,
    polygon_area,
    rasterize_polygon,
    rasterize_polygons,
    rotate_boxes_z,
)


def random_bev_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    centres = rng.uniform(-3, 3, (n, 2))
    sizes = rng.uniform(0.5, 5, (n, 2))
    yaws = rng.uniform(-np.pi, np.pi, (n, 1))
    return np.concatenate([centres, sizes, yaws], axis=1)


def test_grid_shape_and_cell_round_trip() -> None:
    grid = BevGrid(x_range=(0.0, 80.0), y_range=(-40.0, 40.0), cell_size=0.2)
    assert grid.shape == (400, 400)
    cells = np.array([[0, 0], [399, 0], [123, 321]])
    centres = grid.centre_of(cells)
    assert np.allclose(centres[0], [0.1, -39.9])
    assert np.array_equal(grid.cell_of(centres), cells)
    assert grid.inside(np.array([[0, 0], [400, 0], [-1, 5], [5, 399]])).tolist() == [
        True,
        False,
        False,
        True,
    ]


def test_grid_rows_index_y_columns_index_x() -> None:
    grid = BevGrid(x_range=(0.0, 4.0), y_range=(-1.0, 1.0), cell_size=1.0)
    assert grid.shape == (2, 4)  # (ny, nx)
    assert grid.cell_of(np.array([[3.5, -0.5]])).tolist() == [[0, 3]]  # row from y, col from x


def test_grid_rejects_non_divisible_extent() -> None:
    with pytest.raises(ConfigError, match="whole number"):
        BevGrid(x_range=(0.0, 1.0), y_range=(0.0, 1.0), cell_size=0.3)
    for bad in [(0.0, float("inf")), (float("nan"), 1.0)]:
        with pytest.raises(ConfigError, match="not finite"):
            BevGrid(x_range=bad, y_range=(0.0, 1.0), cell_size=0.5)


def test_grid_config_is_one_roi_and_square_cells() -> None:
    grid = GridConfig()  # KITTI, Fig. 3
    assert grid.bev == BevGrid(x_range=(0.0, 80.0), y_range=(-40.0, 40.0), cell_size=0.2)
    assert grid.bev.shape == (400, 400) and grid.roi.z_range == (-3.0, 1.0)
    bad = [
        ({"cell_size": 0.3}, r"model\.grid\.x_range: .* whole number"),
        ({"y_range": (0.0, 1.1)}, r"model\.grid\.y_range: .* whole number"),
        ({"cell_size": 0.0}, r"model\.grid\.cell_size must be positive"),
        ({"z_range": (1.0, -3.0)}, r"model\.grid\.z_range must be .* low < high"),
        ({"x_range": (0.0, float("inf"))}, r"model\.grid\.x_range must be finite"),
    ]
    for change, message in bad:
        with pytest.raises(ConfigError, match=message):
            GridConfig(**change)


def test_roi_is_strict() -> None:
    roi = Roi(x_range=(0.0, 10.0), y_range=(-5.0, 5.0), z_range=(-3.0, 1.0))
    points = np.array([[0.0, 0, 0], [0.1, 0, 0], [10.0, 0, 0], [5, 4.99, 0.99], [5, 0, -3.0]])
    assert roi.contains(points).tolist() == [False, True, False, True, False]
    with pytest.raises(ConfigError):
        Roi(x_range=(1.0, 1.0), y_range=(0.0, 1.0), z_range=(0.0, 1.0))


def test_bev_corners_are_counter_clockwise_and_sized(rng: np.random.Generator) -> None:
    boxes = random_bev_boxes(rng, 20)
    for corners, box in zip(bev_corners(boxes), boxes, strict=False):
        assert polygon_area(corners) == pytest.approx(box[2] * box[3])  # positive: CCW
    front_left = bev_corners(np.array([[1.0, 2.0, 4.0, 2.0, np.pi / 2]]))[0, 0]
    assert np.allclose(front_left, [0.0, 4.0])  # heading +y: front is +y, left is -x


def test_box_corners_3d_span_the_height() -> None:
    corners = box_corners_3d(np.array([[0.0, 0, 1.0, 4, 2, 1.5, 0.3]]))[0]
    assert np.allclose(corners[:4, 2], 0.25) and np.allclose(corners[4:, 2], 1.75)


def test_points_in_box_rotated() -> None:
    box = np.array([0.0, 0, 0, 4, 2, 2, np.pi / 2])  # long side along y
    points = np.array([[0.0, 1.9, 0], [0.0, 2.1, 0], [0.9, 0, 0], [1.1, 0, 0], [0, 0, 1.1]])
    assert points_in_box(points, box).tolist() == [True, False, True, False, False]


def test_points_in_boxes_matches_single_box(rng: np.random.Generator) -> None:
    points = rng.uniform(-6, 6, (2000, 3))
    boxes = np.concatenate(
        [rng.uniform(-3, 3, (5, 3)), rng.uniform(1, 4, (5, 3)), rng.uniform(-3, 3, (5, 1))], axis=1
    )
    inside = points_in_boxes(points, boxes)
    for m, box in enumerate(boxes):
        assert np.array_equal(inside[m], points_in_box(points, box))
    assert points_in_boxes(points, np.zeros((0, 7))).shape == (0, 2000)


def test_rotate_boxes_round_trip(rng: np.random.Generator) -> None:
    boxes = np.concatenate(
        [rng.normal(size=(6, 3)), rng.uniform(1, 3, (6, 3)), rng.uniform(-3, 3, (6, 1))], axis=1
    )
    back = rotate_boxes_z(rotate_boxes_z(boxes, 0.7), -0.7)
    assert np.allclose(back[:, :6], boxes[:, :6])
    assert np.allclose(np.cos(back[:, 6] - boxes[:, 6]), 1.0)


def test_points_in_polygon_even_odd_and_half_open() -> None:
    square = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    points = np.array([[0.5, 0.5], [1.5, 0.5], [0.0, 0.5], [1.0, 0.5], [0.5, 0.0], [0.5, 1.0]])
    # Half-open: the low-x / low-y edges belong to the square, the high ones do not.
    assert points_in_polygon(points, square).tolist() == [True, False, True, False, True, False]


def test_rasterize_axis_aligned_box_exact_cells() -> None:
    grid = BevGrid(x_range=(0.0, 10.0), y_range=(0.0, 10.0), cell_size=1.0)
    footprint = bev_corners(np.array([[5.0, 5.0, 4.0, 2.0, 0.0]]))[0]  # x 3..7, y 4..6
    mask = rasterize_polygon(grid, footprint)
    expected = np.zeros((10, 10), dtype=bool)
    expected[4:6, 3:7] = True  # centres 3.5..6.5 in x, 4.5..5.5 in y
    assert np.array_equal(mask, expected)


def test_adjacent_footprints_share_no_cell() -> None:
    grid = BevGrid(x_range=(0.0, 8.0), y_range=(0.0, 8.0), cell_size=0.5)
    left = np.array([[1.0, 1.0], [4.0, 1.0], [4.0, 5.0], [1.0, 5.0]])
    right = left + np.array([3.0, 0.0])
    masks = rasterize_polygons(grid, [left, right])
    assert not (masks[0] & masks[1]).any()
    assert (
        masks.sum() == rasterize_polygon(grid, np.array([[1.0, 1], [7, 1], [7, 5], [1, 5]])).sum()
    )


def test_rasterize_counts_centres_on_the_low_edges() -> None:
    # Edges placed exactly on cell centres (as the grid computes them): the low-x / low-y centres
    # belong to the polygon (footprint rule), however the window arithmetic rounds.
    grid = BevGrid(x_range=(-39.68, 0.64), y_range=(-39.68, 0.64), cell_size=0.16)
    xc, yc = grid.x_centres(), grid.y_centres()
    for a, b in [(3, 40), (7, 100), (50, 51), (0, 251)]:
        polygon = np.array([[xc[a], yc[a]], [xc[b], yc[a]], [xc[b], yc[b]], [xc[a], yc[b]]])
        expected = np.zeros(grid.shape, dtype=bool)
        expected[a:b, a:b] = True
        assert np.array_equal(rasterize_polygon(grid, polygon), expected), (a, b)


def test_slanted_shared_edge_is_claimed_exactly_once(rng: np.random.Generator) -> None:
    # Two polygons split a band along a slanted edge between two cell centres, so the centres
    # between them lie on the edge up to rounding: each cell of the band belongs to one polygon.
    for cell, low in [(0.1, -40.0), (0.16, -39.68), (0.2, -51.2), (0.3, -40.0)]:
        grid = BevGrid(
            x_range=(low, low + 100 * cell), y_range=(low, low + 100 * cell), cell_size=cell
        )
        xc, yc = grid.x_centres(), grid.y_centres()
        for _ in range(25):
            i, k = rng.integers(10, 90, 2)
            p, q = np.array([xc[i], yc[0]]), np.array([xc[k], yc[99]])
            left = np.array([p, q, [low - 1, q[1]], [low - 1, p[1]]])
            right = np.array([p, [low + 100 * cell + 1, p[1]], [low + 100 * cell + 1, q[1]], q])
            masks = rasterize_polygons(grid, [left, right])
            assert not (masks[0] & masks[1]).any()
            assert (masks[0] | masks[1])[0:99].all()


def test_rasterize_area_converges_to_polygon_area(rng: np.random.Generator) -> None:
    grid = BevGrid(x_range=(-10.0, 10.0), y_range=(-10.0, 10.0), cell_size=0.05)
    for box in random_bev_boxes(rng, 5):
        mask = rasterize_polygon(grid, bev_corners(box[None])[0])
        assert mask.sum() * grid.cell_area == pytest.approx(box[2] * box[3], rel=0.03)


def test_rasterize_outside_grid_is_empty() -> None:
    grid = BevGrid(x_range=(0.0, 4.0), y_range=(0.0, 4.0), cell_size=1.0)
    far = np.array([[10.0, 10], [11, 10], [11, 11]])
    assert not rasterize_polygon(grid, far).any()


def test_bev_iou_matches_shapely(rng: np.random.Generator) -> None:
    a, b = random_bev_boxes(rng, 40), random_bev_boxes(rng, 30)
    iou = bev_iou(a, b)
    ca, cb = bev_corners(a), bev_corners(b)
    for i in range(len(a)):
        for j in range(len(b)):
            pa, pb = Polygon(ca[i]), Polygon(cb[j])
            expected = pa.intersection(pb).area / pa.union(pb).area
            assert iou[i, j] == pytest.approx(expected, abs=1e-9)


def test_bev_iou_special_cases() -> None:
    box = np.array([[10.0, -3.0, 4.0, 2.0, 0.4]])
    assert bev_iou(box, box)[0, 0] == pytest.approx(1.0, abs=1e-12)
    # Aligned boxes shifted by d along their length: IoU = (l - d) / (l + d).
    shifted = box.copy()
    shifted[0, :2] += 1.0 * np.array([np.cos(0.4), np.sin(0.4)])
    assert bev_iou(box, shifted)[0, 0] == pytest.approx(3.0 / 5.0)
    touching = box.copy()
    touching[0, :2] += 4.0 * np.array([np.cos(0.4), np.sin(0.4)])
    assert bev_iou(box, touching)[0, 0] == pytest.approx(0.0, abs=1e-9)
    rotated = box.copy()
    rotated[0, 4] += np.pi  # the same rectangle
    assert bev_iou(box, rotated)[0, 0] == pytest.approx(1.0)
    assert bev_iou(box, np.zeros((0, 5))).shape == (1, 0)


def test_iou_3d_axis_aligned_by_hand() -> None:
    a = np.array([[0.0, 0, 0, 2, 2, 2, 0]])
    b = np.array([[1.0, 0, 1, 2, 2, 2, 0]])  # overlap 1 x 2 x 1 = 2, union 8 + 8 - 2
    assert iou_3d(a, b)[0, 0] == pytest.approx(2 / 14)
    assert iou_3d(a, a)[0, 0] == pytest.approx(1.0)


def test_iou_3d_matches_shapely_times_height(rng: np.random.Generator) -> None:
    bev = random_bev_boxes(rng, 10)
    z = rng.uniform(-1, 1, (10, 1))
    dz = rng.uniform(0.5, 2, (10, 1))
    boxes = np.concatenate([bev[:, :2], z, bev[:, 2:4], dz, bev[:, 4:5]], axis=1)
    iou = iou_3d(boxes, boxes[::-1].copy())
    corners = bev_corners(bev)
    for i in range(10):
        j = 9 - i
        inter = Polygon(corners[i]).intersection(Polygon(corners[j])).area
        lo = max(z[i, 0] - dz[i, 0] / 2, z[j, 0] - dz[j, 0] / 2)
        hi = min(z[i, 0] + dz[i, 0] / 2, z[j, 0] + dz[j, 0] / 2)
        inter *= max(hi - lo, 0.0)
        union = np.prod(boxes[i, 3:6]) + np.prod(boxes[j, 3:6]) - inter
        assert iou[i, i] == pytest.approx(inter / union, abs=1e-9)  # column i holds box 9 - i


def test_unique_points_is_np_unique_by_rows(rng) -> None:
    """`convex_hull`'s dedupe gives np.unique(axis=0)'s rows in its order, so Qhull's input and
    every hull are unchanged: cell corners on a lattice (many repeats), signed zeros, empty."""
    from cowin.geometry.rect import unique_points

    for n in (0, 1, 2, 3, 7, 50, 400):
        points = rng.integers(-3, 4, size=(n, 2)) * 0.4
        np.testing.assert_array_equal(unique_points(points), np.unique(points, axis=0))
    zeros = np.array([[0.0, -0.0], [-0.0, 0.0], [1.0, 2.0]])
    assert len(unique_points(zeros)) == len(np.unique(zeros, axis=0)) == 2


def test_convex_hull_is_ccw_and_handles_degenerate_sets() -> None:
    points = np.array([[0.0, 0], [2, 0], [2, 1], [0, 1], [1, 0.5]])
    hull = convex_hull(points)
    assert len(hull) == 4 and polygon_area(hull) == pytest.approx(2.0)
    assert len(convex_hull(np.array([[0.0, 0], [1, 1], [2, 2]]))) == 2  # collinear
    assert len(convex_hull(np.array([[1.0, 1.0]]))) == 1


def _same_cycle(a: np.ndarray, b: np.ndarray) -> bool:
    return len(a) == len(b) and any(np.array_equal(np.roll(a, k, axis=0), b) for k in range(len(a)))


def test_lattice_hull_is_qhulls_hull(rng) -> None:
    """The exact integer hull has Qhull's vertices in Qhull's (counter-clockwise) order, on
    small lattices full of collinear and repeated points, and the same degenerate answers."""
    from cowin.geometry import lattice_hull

    for n in (1, 2, 3, 5, 12, 40, 200):
        for _ in range(20):
            points = rng.integers(-4, 5, size=(n, 2))
            got = lattice_hull(points)
            want = convex_hull(points.astype(np.float64))
            if len(want) >= 3:
                assert _same_cycle(got.astype(np.float64), want)
                assert polygon_area(got.astype(np.float64)) > 0
            else:  # a point, or the two extremes of a collinear set
                assert {tuple(p) for p in got} == {tuple(p) for p in want.astype(np.int64)}
    assert lattice_hull(np.array([[0, 0], [1, 1], [2, 2], [3, 3]])).tolist() == [[0, 0], [3, 3]]


def test_hulls_min_area_rects_least_area_and_covering(rng) -> None:
    """Batched calipers: each rectangle covers its hull and has the least area over the hull's
    edge directions (a brute force, one hull at a time)."""
    from cowin.geometry import hulls_min_area_rects

    hulls = [convex_hull(rng.normal(0.0, 2.0, (n, 2))) for n in (1, 2, 3, 4, 9, 30, 30, 100)]
    rects = hulls_min_area_rects(hulls)
    for hull, rect in zip(hulls, rects, strict=True):
        edges = np.roll(hull, -1, axis=0) - hull
        areas = []
        for angle in np.arctan2(edges[:, 1], edges[:, 0]):
            axes = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
            extent = np.ptp(hull @ axes.T, axis=0)
            areas.append(extent[0] * extent[1])
        assert rect[2] * rect[3] == pytest.approx(min(areas), abs=1e-9)
        assert rect[2] >= rect[3] and -np.pi / 2 <= rect[4] < np.pi / 2
        cos, sin = np.cos(rect[4]), np.sin(rect[4])
        local = (hull - rect[:2]) @ np.array([[cos, -sin], [sin, cos]])
        assert (np.abs(local) <= rect[2:4] / 2 + 1e-9).all()
    assert hulls_min_area_rects([]).shape == (0, 5)


def test_min_area_rect_ties_do_not_follow_float_noise(rng) -> None:
    """Lattice hulls often fit several rectangles of one area; which one is chosen must not hang
    on the rounding of where the hull lies or where its vertex list starts."""
    from cowin.geometry import hulls_min_area_rects, lattice_hull

    cell = 0.4
    for _ in range(200):
        hull = lattice_hull(rng.integers(0, 6, size=(int(rng.integers(3, 9)), 2))) * cell
        if len(hull) < 3:
            continue
        shift = rng.integers(-200, 200, size=2) * cell
        moved = np.roll(hull + shift, int(rng.integers(len(hull))), axis=0)
        here, there = hulls_min_area_rects([hull, moved])
        assert there[:2] - shift == pytest.approx(here[:2], abs=1e-9)
        assert there[2:] == pytest.approx(here[2:], abs=1e-9)


def test_min_area_rect_recovers_a_rotated_rectangle(rng: np.random.Generator) -> None:
    for box in random_bev_boxes(rng, 10):
        corners = bev_corners(box[None])[0]
        inner = rng.uniform(-0.5, 0.5, (50, 2)) * box[2:4]
        cos, sin = np.cos(box[4]), np.sin(box[4])
        inner = inner @ np.array([[cos, sin], [-sin, cos]]) + box[:2]
        rect = min_area_rect(np.concatenate([corners, inner]))
        length, width = max(box[2], box[3]), min(box[2], box[3])
        assert rect[:2] == pytest.approx(box[:2], abs=1e-9)
        assert rect[2:4] == pytest.approx([length, width], abs=1e-9)
        assert -np.pi / 2 <= rect[4] < np.pi / 2
        got = Polygon(bev_corners(rect[None])[0])
        assert got.symmetric_difference(Polygon(corners)).area == pytest.approx(0.0, abs=1e-9)


def test_mask_min_area_rect_of_rasterised_box() -> None:
    grid = BevGrid(x_range=(0.0, 20.0), y_range=(0.0, 20.0), cell_size=0.1)
    box = np.array([10.0, 10.0, 4.4, 1.8, 0.5])
    rect = mask_min_area_rect(grid, rasterize_polygon(grid, bev_corners(box[None])[0]))
    assert rect[:2] == pytest.approx(box[:2], abs=0.1)
    assert rect[2:4] == pytest.approx(box[2:4], abs=0.25)
    assert np.cos(rect[4] - box[4]) == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(ValueError):
        mask_min_area_rect(grid, np.zeros(grid.shape, dtype=bool))


@pytest.mark.parametrize("yaw", [0.0, 0.3, -1.2, 2.0, np.pi / 2, 3.0])
def test_bev_iou_shared_edge_lines_at_any_heading(yaw: float) -> None:
    """Shifted copies share (nearly) collinear edges: float noise must not count them twice."""
    box = np.array([[10.0, -4.0, 4.0, 2.0, yaw]])
    along = np.array([np.cos(yaw), np.sin(yaw)])
    across = np.array([-np.sin(yaw), np.cos(yaw)])
    for d in np.linspace(0.05, 1.9, 25):
        shifted = box.copy()
        shifted[0, :2] += d * along
        assert bev_iou(box, shifted)[0, 0] == pytest.approx((4 - d) / (4 + d), abs=1e-9)
        shifted = box.copy()
        shifted[0, :2] += 0.5 * d * across
        assert bev_iou(box, shifted)[0, 0] == pytest.approx((2 - d / 2) / (2 + d / 2), abs=1e-9)


@pytest.mark.parametrize("yaw", [0.0, 0.3, 1.1, 2.5])
def test_bev_touching_boxes_do_not_intersect(yaw: float) -> None:
    box = np.array([[1.3, -0.7, 4.0, 2.0, yaw]])
    neighbour = box.copy()
    neighbour[0, :2] += 3.0 * np.array([np.cos(yaw), np.sin(yaw)])  # front edge meets rear edge
    neighbour[0, 2:4] = [2.0, 1.0]  # smaller, so the shared segment is not symmetric
    assert bev_intersection(box, neighbour)[0, 0] == pytest.approx(0.0, abs=1e-9)
