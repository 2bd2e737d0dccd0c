"""experiments/sim2real.py: the probes change what they say and nothing else, and their scores are
right on hand-made cases."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def experiments():
    sys.path.insert(0, str(REPO))  # experiments is a package of the repository, not installed
    try:
        from experiments import probe_metrics, sim2real_legacy

        yield sim2real_legacy, probe_metrics
    finally:
        sys.path.remove(str(REPO))


def test_matched_intensities_follow_the_reference_and_keep_the_order(experiments) -> None:
    legacy, _ = experiments
    rng = np.random.default_rng(0)
    points = rng.random((5000, 4)).astype(np.float32)
    reference = np.quantile(rng.beta(2.0, 8.0, 100_000), legacy.QUANTILES)
    matched = legacy.match_intensity(points, reference)
    np.testing.assert_array_equal(matched[:, :3], points[:, :3])
    order = np.argsort(points[:, 3])
    assert np.all(np.diff(matched[order, 3]) >= 0)  # a monotone map of the old intensities
    assert abs(np.median(matched[:, 3]) - np.median(rng.beta(2.0, 8.0, 100_000))) < 0.01


def test_rewrites_touch_only_their_channel(experiments) -> None:
    legacy, _ = experiments
    points = np.random.default_rng(1).random((10, 4)).astype(np.float32)
    table = legacy.probes(np.linspace(0.0, 1.0, len(legacy.QUANTILES)))
    np.testing.assert_array_equal(table["original"](points), points)
    zero = table["intensity_zero"](points)
    assert not zero[:, 3].any() and np.array_equal(zero[:, :3], points[:, :3])
    up = table["z_up"](points)
    np.testing.assert_allclose(up[:, 2] - points[:, 2], 0.1, atol=1e-6)
    np.testing.assert_array_equal(up[:, [0, 1, 3]], points[:, [0, 1, 3]])
    half = table["half_density"](points)
    np.testing.assert_array_equal(half, points[:: legacy.ROW_STEP["half_density"]])


def box(x: float, y: float, yaw: float = 0.0) -> list[float]:
    return [x, y, 4.0, 2.0, yaw]


def test_matching_recall_and_ap_by_hand(experiments) -> None:
    _, pm = experiments
    gt = np.array([box(10, 0), box(20, 5), box(30, -5)])
    # Two hits (one shifted 0.4 m: IoU 0.82), one false positive scored highest.
    boxes = np.array([box(50, 20), box(10, 0), box(20.4, 5)])
    frame = pm.Frame(boxes=boxes, scores=np.array([0.9, 0.8, 0.7]), gt=gt)
    of_det, of_gt = pm.match(frame, 0.5)
    assert of_det.tolist() == [-1, 0, 1] and of_gt.tolist() == [1, 2, -1]
    assert pm.recall([frame]) == pytest.approx(2 / 3)
    # Precision 0, 1/2, 2/3 at recall 0, 1/3, 2/3: the envelope gives (1/3)(2/3) + (1/3)(2/3).
    assert pm.average_precision([frame]) == pytest.approx(4 / 9)
    assert pm.false_positives(frame).tolist() == [True, False, False]
    assert pm.centre_recall([frame], 1.0) == pytest.approx(2 / 3)
    ignored = pm.Frame(boxes=boxes, scores=frame.scores, gt=gt, ignore=np.array([0, 0, 1], bool))
    assert pm.recall([ignored]) == 1.0 and pm.average_precision([ignored]) == pytest.approx(2 / 3)
    turned = pm.Frame(boxes=np.array([box(10, 0, math.radians(170))]), scores=np.ones(1), gt=gt)
    np.testing.assert_allclose(pm.yaw_errors(turned), [10.0])


def test_the_vehicle_report_tells_a_shape_miss_from_a_missed_car(experiments) -> None:
    _, pm = experiments
    gt = np.array([box(10, 0), box(30, -5)])
    # one detection on the first car's centre, 1 m too long, 0.5 m too narrow, turned 10 deg
    found = np.array([[10.0, 0.0, 5.0, 1.5, math.radians(10)]])
    rows = pm.vehicle_report(pm.Frame(boxes=found, scores=np.array([0.9]), gt=gt))
    assert rows[0]["centre_distance_m"] == 0.0 and 0.3 < rows[0]["best_iou"] < 0.8
    assert (rows[0]["length_error_m"], rows[0]["width_error_m"]) == (1.0, -0.5)
    assert rows[0]["yaw_error_deg"] == 10.0
    assert rows[1]["best_iou"] == 0.0  # the one detection is 20.6 m away
    assert rows[1]["centre_distance_m"] == round(math.hypot(20, 5), 2)
    empty = pm.vehicle_report(pm.Frame(boxes=np.zeros((0, 5)), scores=np.zeros(0), gt=gt))
    assert empty == [{"best_iou": 0.0}, {"best_iou": 0.0}]


def test_what_a_false_positive_sits_on(experiments) -> None:
    _, pm = experiments
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    points = np.array([[1.0, 1.0, -1.7, 0], [1.2, 1.0, -1.0, 0], [1.4, 1.0, -0.6, 0]])
    ground = np.array([True, False, False])
    assert pm.what_it_sits_on(square, points, ground, None) == "vehicle height (1-2.5 m)"
    labels = np.array([40, 70, 70])
    assert pm.what_it_sits_on(square, points, ground, labels) == "vegetation"
    assert pm.what_it_sits_on(square, points[:1], ground[:1], None) == "bare ground"


def test_world_probes_change_one_thing() -> None:
    from cowin.data.synth.probes import (
        is_vehicle,
        paste_vehicles,
        probe_scene,
        some_vehicles,
        turned_vehicles,
        without_vehicles,
    )

    probe = probe_scene(7, 2)
    scene = probe.scene
    vehicles = np.flatnonzero(is_vehicle(scene))
    assert len(vehicles) > 1 and not scene.actors.moving.any()  # parked at t = 0
    empty = without_vehicles(scene)
    assert not is_vehicle(empty).any() and len(empty.actors) == len(scene.actors) - len(vehicles)
    lone = some_vehicles(scene, vehicles[:1])
    assert is_vehicle(lone).sum() == 1
    assert set(np.unique(lone.actors.parts.object_id)) <= set(range(len(lone.actors)))
    turned = turned_vehicles(scene, math.radians(30))
    np.testing.assert_allclose(
        turned.actors.yaw[vehicles] - scene.actors.yaw[vehicles], math.radians(30)
    )
    assert np.array_equal(
        turned.actors.yaw[~is_vehicle(scene)], scene.actors.yaw[~is_vehicle(scene)]
    )
    # The empty street, cast with the same draws, keeps the static world where it was.
    full, bare = probe.cast(), probe.cast(empty)
    assert not any(i.class_name in ("Car", "Van", "Truck") for i in bare.frame.instances)
    assert len(bare.frame.points) > 0.8 * len(full.frame.points)
    # A pasted vehicle stands on the scan's ground and replaces the points in its box.
    ground = np.c_[
        np.random.default_rng(0).uniform(-20, 20, (4000, 2)), np.full(4000, -2.0), np.zeros(4000)
    ]
    car = np.array([[10.0, 0.0, -0.5, 0.5], [10.5, 0.3, 0.2, 0.5]], dtype=np.float32)
    pasted, boxes = paste_vehicles(
        ground.astype(np.float32), [car], np.array([[10, 0, 0.0, 4, 2, 1.5, 0]])
    )
    assert boxes[0, 2] - boxes[0, 5] / 2 == pytest.approx(-2.0, abs=0.01)
    assert (
        len(pasted) < len(ground) + 2 and np.isclose(pasted[-2:, 2], car[:, 2] - 2.0 + 0.75).all()
    )


def test_the_probes_take_config_overrides(monkeypatch) -> None:
    """``--set`` reaches the checkpoint the probes load (the hull column of issue 26's targets)."""
    monkeypatch.syspath_prepend(str(REPO))  # experiments is the repository's package
    from experiments.sim2real import Probe

    shipped = REPO / "checkpoints" / "cowin_synthetic.pt"
    assert Probe(shipped, "cpu").predictor.cfg.postprocess.box_fit == "soft_moments"
    hull = Probe(shipped, "cpu", ("postprocess.box_fit=hull",))
    assert hull.predictor.cfg.postprocess.box_fit == "hull"
