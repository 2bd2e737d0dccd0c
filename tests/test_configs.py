"""Every YAML in configs/ loads and builds; the ablation rows add one component each (§4.4)."""

from pathlib import Path

import pytest
import torch

from cowin.config import load
from cowin.errors import ConfigError
from cowin.model import ModelConfig, build_model, check_model_config
from cowin.structures import PointBatch

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
ALL = sorted(CONFIGS.rglob("*.yaml"))
# sizes shrunk so that building all of them stays fast; the ROI and the switches stay the file's
SMALL = [
    "decoder.num_queries=4",
    "decoder.hidden_dim=16",
    "decoder.heads=2",
    "decoder.ffn_dim=16",
    "decoder.pixel_dim=8",
    "decoder.pixel_ffn_dim=8",
    "decoder.pixel_heads=2",
    "decoder.mask_dim=8",
    "spcn.embed_dim=8",
    "spcn.heads=[1,1,1,1]",
    "resnet50.width=4",
]


def test_the_expected_configs_exist():
    names = {str(p.relative_to(CONFIGS)) for p in ALL}
    expected = {"kitti.yaml", "semantickitti.yaml", "waymo.yaml", "synthetic.yaml"} | {
        f"ablation/{row}.yaml" for row in ("baseline", "afn", "spcn", "ggit", "cowin")
    }
    assert expected <= names


@pytest.mark.parametrize("path", ALL, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_every_config_loads_validates_and_builds(path):
    cfg = load(ModelConfig, path)
    check_model_config(cfg)  # at the file's own sizes
    model = build_model(load(ModelConfig, path, SMALL))
    assert sum(p.numel() for p in model.parameters()) > 0
    assert model.decoder.heads.class_head.out_features == cfg.num_classes + 1


def test_kitti_roi_is_the_papers_figure_3():
    cfg = load(ModelConfig, CONFIGS / "kitti.yaml")
    assert cfg.afn.x_range == (0.0, 80.0) and cfg.afn.y_range == (-40.0, 40.0)
    assert cfg.bev_shape == (400, 400)
    assert load(ModelConfig, CONFIGS / "kitti.yaml", ["encoder=pillars"]).bev_shape == (400, 400)


def test_ablation_rows_add_one_component_at_a_time():
    def switches(row: str) -> tuple:
        cfg = load(ModelConfig, CONFIGS / "ablation" / f"{row}.yaml")
        afn_ggit = cfg.encoder == "afn" and cfg.afn.use_ggit
        spcn_ggit = cfg.backbone == "spcn" and cfg.spcn.use_ggit
        return cfg.encoder, cfg.backbone, afn_ggit and spcn_ggit, cfg.decoder.use_ggit

    assert switches("baseline") == ("pillars", "resnet50", False, False)
    assert switches("afn") == ("afn", "resnet50", False, False)
    assert switches("spcn") == ("afn", "spcn", False, False)
    assert switches("ggit") == ("afn", "spcn", True, False)
    assert switches("cowin") == ("afn", "spcn", True, True)
    # the full row is the defaults on the ablation's dataset
    full = load(ModelConfig, CONFIGS / "ablation" / "cowin.yaml")
    assert full == load(ModelConfig, CONFIGS / "semantickitti.yaml")


def test_unknown_keys_and_impossible_values_in_a_file(tmp_path):
    typo = tmp_path / "typo.yaml"
    typo.write_text("base: " + str(CONFIGS / "kitti.yaml") + "\ndecoder:\n  num_query: 10\n")
    with pytest.raises(ConfigError, match=r"decoder\.num_query"):
        load(ModelConfig, typo)
    too_big = tmp_path / "window.yaml"
    too_big.write_text("spcn:\n  window: 40\n  min_window: 40\n")
    with pytest.raises(ConfigError, match="larger than"):
        check_model_config(load(ModelConfig, too_big))


def test_the_synthetic_config_runs_a_forward():
    torch.manual_seed(0)
    model = build_model(load(ModelConfig, CONFIGS / "synthetic.yaml", SMALL)).eval()
    points = torch.rand(2000, 4) * torch.tensor([40.0, 40.0, 4.0, 1.0]) + torch.tensor(
        [0.0, -20.0, -3.0, 0.0]
    )
    with torch.no_grad():
        preds = model(PointBatch.from_list([points]))
    assert preds.mask_logits.shape == (1, 4, 200, 200)
