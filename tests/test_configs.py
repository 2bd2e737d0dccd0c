"""Every YAML in configs/ loads as an experiment and builds; the ablation rows add one part each."""

import re
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from cowin.errors import ConfigError
from cowin.experiment import load_experiment
from cowin.model import ModelConfig, build_model, check_model_config
from cowin.structures import PointBatch

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
ALL = sorted(CONFIGS.rglob("*.yaml"))
# sizes shrunk so that building all of them stays fast; the ROI and the switches stay the file's
SMALL = [
    "model.decoder.num_queries=4",
    "model.decoder.hidden_dim=16",
    "model.decoder.heads=2",
    "model.decoder.ffn_dim=16",
    "model.decoder.pixel_dim=8",
    "model.decoder.pixel_ffn_dim=8",
    "model.decoder.pixel_heads=2",
    "model.decoder.mask_dim=8",
    "model.spcn.embed_dim=8",
    "model.spcn.heads=[1,1,1,1]",
    "model.resnet50.width=4",
]
ROWS = ("baseline", "afn", "spcn", "ggit", "cowin")


def model_config(path: Path, overrides: list[str] | None = None) -> ModelConfig:
    """The ``model`` section of an experiment file, as every command reads it."""
    return load_experiment(path, overrides or []).model


def test_the_expected_configs_exist():
    names = {str(p.relative_to(CONFIGS)) for p in ALL}
    expected = {"kitti.yaml", "semantickitti.yaml", "waymo.yaml", "synthetic.yaml"} | {
        f"ablation/{row}.yaml" for row in ROWS
    }
    assert expected <= names


@pytest.mark.parametrize("path", ALL, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_every_config_loads_validates_and_builds(path):
    cfg = model_config(path)
    check_model_config(cfg)  # at the file's own sizes
    model = build_model(model_config(path, SMALL))
    assert sum(p.numel() for p in model.parameters()) > 0
    assert model.decoder.heads.class_head.out_features == cfg.num_classes + 1


def test_kitti_roi_is_the_papers_figure_3():
    cfg = model_config(CONFIGS / "kitti.yaml")
    assert cfg.grid.x_range == (0.0, 80.0) and cfg.grid.y_range == (-40.0, 40.0)
    assert cfg.bev_shape == (400, 400)
    assert model_config(CONFIGS / "kitti.yaml", ["model.encoder=pillars"]).bev_shape == (400, 400)


def test_ablation_rows_add_one_component_at_a_time():
    def switches(row: str) -> tuple:
        cfg = model_config(CONFIGS / "ablation" / f"{row}.yaml")
        afn_ggit = cfg.encoder == "afn" and cfg.afn.use_ggit
        spcn_ggit = cfg.backbone == "spcn" and cfg.spcn.use_ggit
        return cfg.encoder, cfg.backbone, afn_ggit and spcn_ggit, cfg.decoder.use_ggit

    assert switches("baseline") == ("pillars", "resnet50", False, False)
    assert switches("afn") == ("afn", "resnet50", False, False)
    assert switches("spcn") == ("afn", "spcn", False, False)
    assert switches("ggit") == ("afn", "spcn", True, False)
    assert switches("cowin") == ("afn", "spcn", True, True)
    # the full row is the defaults on the ablation's dataset
    full = model_config(CONFIGS / "ablation" / "cowin.yaml")
    assert full == model_config(CONFIGS / "semantickitti.yaml")
    # every row, the pillars baseline included, sees the same ROI and cells
    grids = {model_config(CONFIGS / "ablation" / f"{row}.yaml").grid for row in ROWS}
    assert grids == {full.grid}


def test_unknown_keys_and_impossible_values_in_a_file(tmp_path):
    typo = tmp_path / "typo.yaml"
    typo.write_text(f"base: {CONFIGS / 'kitti.yaml'}\nmodel:\n  decoder:\n    num_query: 10\n")
    with pytest.raises(ConfigError, match=r"model\.decoder\.num_query"):
        model_config(typo)
    too_big = tmp_path / "window.yaml"
    too_big.write_text("model:\n  spcn:\n    window: 40\n    min_window: 40\n")
    with pytest.raises(ConfigError, match="larger than"):
        check_model_config(model_config(too_big))


def test_an_error_blames_the_flag_or_the_file_that_caused_it(tmp_path):
    """``--set train.step=20`` is the flag's typo, not the YAML file's; a key in the file is the
    file's; the closest known key is suggested either way."""
    typo = (
        r"^--set train\.step=20: unknown config key\(s\): train\.step \(did you mean train\.steps"
    )
    with pytest.raises(ConfigError, match=typo):
        load_experiment(CONFIGS / "tiny.yaml", ["train.step=20"])
    with pytest.raises(ConfigError, match=r"^--set train\.steps=many: train\.steps: expected an"):
        load_experiment(CONFIGS / "tiny.yaml", ["train.steps=many"])
    old = tmp_path / "old.yaml"
    old.write_text("model:\n  afn:\n    voxel_size: [0.2, 0.25, 0.5]\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(old))}: unknown config key\(s\): mod"):
        load_experiment(old, ["train.steps=3"])


def test_a_string_choice_is_checked_at_load_naming_the_choices():
    from cowin.experiment import load_experiment

    with pytest.raises(
        ConfigError, match=r"train\.best_metric: 'mask_ap_50' is not one of mask_ap,"
    ):
        load_experiment(CONFIGS / "tiny.yaml", ["train.best_metric=mask_ap_50"])
    with pytest.raises(ConfigError, match=r"data\.val_split: 'test' is not one of train, val"):
        load_experiment(CONFIGS / "tiny.yaml", ["data.format=synthetic", "data.val_split=test"])
    kitti_only = r"'kitti_bev_ap70_moderate' is reported on kitti data only"
    with pytest.raises(ConfigError, match=kitti_only):
        load_experiment(
            CONFIGS / "tiny.yaml",
            ["data.format=synthetic", "train.best_metric=kitti_bev_ap70_moderate"],
        )


def test_the_synthetic_config_runs_a_forward():
    torch.manual_seed(0)
    model = build_model(model_config(CONFIGS / "synthetic.yaml", SMALL)).eval()
    points = torch.rand(2000, 4) * torch.tensor([40.0, 40.0, 4.0, 1.0]) + torch.tensor(
        [0.0, -20.0, -3.0, 0.0]
    )
    with torch.no_grad():
        preds = model(PointBatch.from_list([points]))
    assert preds.mask_logits.shape == (1, 4, 200, 200)


AUGMENT_ROWS = {"sim2real_cpu"}  # the same model, trained with more augmentation
# a second-seed row and the row it repeats
SEED_ROWS = {
    "cowin_seed1_cpu": "../kitti_cpu",
    "baseline_seed1_cpu": "baseline_cpu",
    "cowin_long_seed1_cpu": "cowin_long_cpu",
}
# a longer-schedule row and the row it lengthens: more steps (and their cadence) and nothing else
SCHEDULE_ROWS = {
    "cowin_long_cpu": "../kitti_cpu",
    "baseline_long_cpu": "baseline_cpu",
    "realtime_long_cpu": "../kitti_realtime",
    "cowin_world_cpu": "../kitti_cpu",  # the long row's recipe, trained on the new world
    "baseline_world_cpu": "baseline_cpu",  # the baseline's long row, trained on the new world
}


def test_cpu_budget_rows_share_grid_schedule_data_and_seed():
    """Issue 10: every row of the CPU-budget ablation differs from the main model in its model
    switches only (or, for the sim-to-real row, in its augmentation only), so the table compares
    one thing and nothing else."""
    main = load_experiment(CONFIGS / "kitti_cpu.yaml")
    rows = sorted((CONFIGS / "results").glob("*.yaml"))
    assert {p.stem for p in rows} >= {"baseline_cpu", "afn_cpu", "spcn_cpu", "ggit_cpu"}
    assert {p.stem for p in rows} >= AUGMENT_ROWS
    for path in rows:
        if path.stem in SEED_ROWS.keys() | SCHEDULE_ROWS.keys() | RECIPE_ROWS.keys():
            continue  # the seed, schedule and recipe rows have tests of their own below
        row = load_experiment(path)
        changed = "augment" if path.stem in AUGMENT_ROWS else "model"
        assert getattr(row, changed) != getattr(main, changed), path
        assert row.model.grid == main.model.grid, path
        for section in ("model", "train", "data", "targets", "augment", "loss"):
            if section != changed:
                assert getattr(row, section) == getattr(main, section), (path, section)


def row_and_twin(stem: str, twin: str):
    """A results row and the row it repeats (a path relative to configs/results/), checked to be
    equal outside ``train``, which the caller compares."""
    row = load_experiment(CONFIGS / "results" / f"{stem}.yaml")
    base = load_experiment((CONFIGS / "results" / f"{twin}.yaml").resolve())
    for section in ("model", "targets", "augment", "loss", "postprocess"):
        assert getattr(row, section) == getattr(base, section), (stem, section)
    # the loader's workers are execution, as train.threads is: the same batches either way
    assert _data_only(row.data) == _data_only(base.data), (stem, "data")
    return row, base


def _data_only(data):
    return replace(data, num_workers=0, worker_nice=0)


def test_second_seed_rows_change_the_training_seed_only():
    """Issue 10: a second-seed row is its twin with another ``train.seed`` and nothing else, so
    the two runs' gap is run-to-run spread."""
    for stem, twin in SEED_ROWS.items():
        row, base = row_and_twin(stem, twin)
        assert row.train.seed != base.train.seed, stem
        assert replace(row.train, seed=base.train.seed) == base.train, stem


def test_schedule_rows_change_the_schedule_length_only():
    """Issue 10: a longer-schedule row is its twin trained for more steps (with its validation
    and checkpoint cadence and thread count); the same lr, warmup, decay and seed, so its gain
    over the twin is the schedule's."""
    cadence = ("steps", "threads", "val_every", "checkpoint_every")
    long_steps = set()
    for stem, twin in SCHEDULE_ROWS.items():
        row, base = row_and_twin(stem, twin)
        assert row.train.steps > base.train.steps, stem
        same = {name: getattr(base.train, name) for name in cadence}
        assert replace(row.train, **same) == base.train, stem
        long_steps.add(row.train.steps)
    assert len(long_steps) == 1  # the long rows share one schedule, so they compare


# the rows of issue 27's item 4: a twin with one of the convergence study's winning learning
# rates and a longer schedule, and nothing else
RECIPE_ROWS = {
    "cowin_world_2h_cpu": ("../kitti_cpu", "lr_1e-3"),
    "cowin_world_2h_lr2e-3_cpu": ("../kitti_cpu", "lr_2e-3"),
}


def test_recipe_rows_take_the_study_learning_rate_and_a_schedule_only(monkeypatch) -> None:
    """Issue 27 item 4: a 2-hour row is the recipe with a study lr row that won on both seeds
    (1e-3, 2e-3) and more steps; the warmup, decay, batch and seed stay the recipe's."""
    # experiments is the repository's package, not installed
    monkeypatch.syspath_prepend(str(CONFIGS.parent))
    from experiments.study import ROWS

    cadence = ("steps", "threads", "val_every", "checkpoint_every")
    for stem, (twin, study_row) in RECIPE_ROWS.items():
        row, base = row_and_twin(stem, twin)
        studied = load_experiment(
            (CONFIGS / "results" / f"{twin}.yaml").resolve(), ROWS[study_row][0]
        )
        assert row.train.lr == studied.train.lr != base.train.lr, stem
        assert row.train.steps > base.train.steps, stem
        same = {name: getattr(base.train, name) for name in (*cadence, "lr")}
        assert replace(row.train, **same) == base.train, stem


def test_cpu_budget_grid_covers_kittis_labelled_view():
    grid = load_experiment(CONFIGS / "kitti_cpu.yaml").model.grid
    assert grid.x_range[0] <= 0.0 and grid.x_range[1] >= 70.0  # KITTI labels up to ~70 m ahead
    assert grid.y_range[0] <= -40.0 and grid.y_range[1] >= 40.0  # the camera's 90-degree view


def _leaves(data: dict, prefix: str = "") -> dict[str, object]:
    out: dict[str, object] = {}
    for key, value in data.items():
        if isinstance(value, dict):
            out |= _leaves(value, f"{prefix}{key}.")
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_a_config_says_only_what_differs_from_its_bases():
    """No file repeats a value its bases already give: a copied block would drift."""
    from cowin.config import parse_yaml, read_yaml

    for path in sorted(CONFIGS.rglob("*.yaml")):
        own = parse_yaml(path.read_text())
        bases = own.pop("base", None)
        if bases is None:
            continue
        inherited: dict = {}
        for name in [bases] if isinstance(bases, str) else bases:
            inherited |= _leaves(read_yaml(path.parent / name))
        repeated = {k: v for k, v in _leaves(own).items() if k in inherited and inherited[k] == v}
        assert not repeated, (path, repeated)
