# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Mask decoder contract: shapes, aux outputs, masked attention, GGIT, gradients, config checks."""

import pytest
import torch
import torch.nn.functional as F

from cowin.decoder.heads import attention_keep, mask_logits
from cowin.decoder.pixel_decoder import split_levels
from cowin.decoder.transformer import MultiHeadAttention
from cowin.errors import ConfigError


def test_shapes_and_aux_in_training(tiny):
    features, bev, ggit = tiny.inputs()
    preds = tiny.build().train()(features, bev, ggit)
    assert preds.class_logits.shape == (2, 5, tiny.num_classes + 1)
    assert preds.mask_embedding.shape == (2, 5, tiny.cfg.mask_dim)
    assert preds.pixel_embedding.shape == (2, tiny.cfg.mask_dim, 32, 32)
    assert preds.mask_logits.shape == (2, 5, 32, 32)
    assert len(preds.aux) == tiny.cfg.layers  # the initial queries' + every layer's but the last
    assert preds.layers == [*preds.aux, preds]
    for aux in preds.aux:
        assert aux.pixel_embedding is preds.pixel_embedding and not aux.aux  # shared, not copied
        assert aux.mask_embedding.shape == preds.mask_embedding.shape


def test_mask_logits_are_the_embeddings_product(tiny):
    features, bev, ggit = tiny.inputs()
    with torch.no_grad():
        preds = tiny.build().eval()(features, bev, ggit)
    embedding, pixel = preds.mask_embedding, preds.pixel_embedding
    explicit = torch.zeros(2, 5, 32, 32)
    for b in range(2):
        for q in range(5):  # M_q = m_q . PixelFeatures at every cell
            explicit[b, q] = (embedding[b, q, :, None, None] * pixel[b]).sum(0)
    torch.testing.assert_close(preds.mask_logits, explicit, atol=1e-5, rtol=1e-5)


def test_aux_predictions_are_the_heads_on_each_layers_queries(tiny):
    features, bev, ggit = tiny.inputs()
    decoder = tiny.build().train()
    outputs = []
    for layer in decoder.layers:
        layer.register_forward_hook(lambda module, args, out: outputs.append(out))
    with torch.no_grad():
        preds = decoder(features, bev, ggit)
        initial = decoder.query_feat[None].expand(2, -1, -1)
        expected = [decoder.heads(q) for q in [initial, *outputs]]  # before layer 1, after each
    assert len(outputs) == tiny.cfg.layers
    for got, (class_logits, mask_embedding) in zip(preds.layers, expected, strict=True):
        torch.testing.assert_close(got.class_logits, class_logits)
        torch.testing.assert_close(got.mask_embedding, mask_embedding)


def test_eval_skips_aux_unless_asked_and_the_initial_queries_are_optional(tiny):
    features, bev, ggit = tiny.inputs()
    with torch.no_grad():
        plain = tiny.build().eval()(features, bev, ggit)
        with_aux = tiny.build(aux_in_eval=True).eval()(features, bev, ggit)
        no_initial = tiny.build(aux_in_eval=True, supervise_initial_queries=False)
        layers_only = no_initial.eval()(features, bev, ggit)
    assert plain.aux == [] and len(with_aux.aux) == tiny.cfg.layers
    torch.testing.assert_close(plain.mask_logits, with_aux.mask_logits)
    assert len(layers_only.aux) == tiny.cfg.layers - 1
    for got, expected in zip(layers_only.aux, with_aux.aux[1:], strict=True):
        torch.testing.assert_close(got.class_logits, expected.class_logits)


def test_non_square_map_and_backbone_strides_in_deformable_levels(tiny):
    gen = torch.Generator().manual_seed(0)
    Y, X = 48, 32
    features = [
        torch.randn(1, s.channels, Y // s.stride, X // s.stride, generator=gen) for s in tiny.specs
    ]
    decoder = tiny.build(deform_strides=(4, 8, 16)).eval()
    preds = decoder(features, torch.randn(1, tiny.bev_channels, Y, X), None)
    assert preds.mask_logits.shape == (1, 5, Y, X)


def test_every_parameter_gets_a_gradient_including_ggit_and_masked_attention(tiny):
    features, bev, ggit = tiny.inputs()
    decoder = tiny.build(masked_attention=True).train()
    with torch.no_grad():  # Deformable DETR zero-inits these, which blocks the position's gradient
        for layer in decoder.pixel_decoder.layers:
            layer.attn.sampling_offsets.weight.normal_(std=0.1)
            layer.attn.attention_weights.weight.normal_(std=0.1)
    preds = decoder(features, bev, ggit)
    loss = sum(p.class_logits.sum() + p.mask_logits.sum() for p in [preds, *preds.aux])
    loss.backward()
    missing = [n for n, p in decoder.named_parameters() if p.grad is None or not p.grad.abs().sum()]
    assert missing == []


def test_deterministic_under_a_seed(tiny):
    features, bev, ggit = tiny.inputs()
    with torch.no_grad():
        first = tiny.build(seed=3).eval()(features, bev, ggit)
        second = tiny.build(seed=3).eval()(features, bev, ggit)
        other = tiny.build(seed=4).eval()(features, bev, ggit)
    assert torch.equal(first.mask_logits, second.mask_logits)
    assert torch.equal(first.class_logits, second.class_logits)
    assert not torch.equal(first.class_logits, other.class_logits)


def test_ggit_is_used_when_given_and_absent_without_it(tiny):
    features, bev, ggit = tiny.inputs()
    decoder = tiny.build().eval()
    with torch.no_grad():
        a = decoder(features, bev, ggit).class_logits
        b = decoder(features, bev, ggit + 1.0).class_logits
    assert not torch.allclose(a, b)
    no_ggit = tiny.build(use_ggit=False)
    assert not any("ggit" in name for name, _ in no_ggit.named_parameters())
    assert not any("ggit" in name for name, _ in tiny.build(ggit_dim=None).named_parameters())


def test_empty_bev_gives_finite_outputs(tiny):
    features, bev, ggit = tiny.inputs()
    zeros = [torch.zeros_like(f) for f in features]
    for changes in ({}, {"masked_attention": True}):
        preds = tiny.build(**changes).train()(zeros, torch.zeros_like(bev), torch.zeros_like(ggit))
        assert all(torch.isfinite(p.mask_logits).all() for p in [preds, *preds.aux])


def test_masked_attention_changes_the_result_with_the_same_weights(tiny):
    features, bev, ggit = tiny.inputs(size=64)
    strides = {"deform_strides": (4, 8, 16)}
    plain = tiny.build(**strides).eval()
    masked = tiny.build(**strides, masked_attention=True).eval()
    masked.load_state_dict(plain.state_dict())
    with torch.no_grad():
        memory, pixel = masked.pixel_decoder(features, bev)
        embedding = masked.heads(masked.query_feat[None].expand(2, -1, -1))[1]
        # memory is coarsest first, and the first layer attends to memory[0]
        keep = attention_keep(embedding, pixel, memory[0].shape[-2:])
        assert not keep.all()  # the precondition: the initial masks do exclude some cells
        assert not torch.allclose(
            plain(features, bev, ggit).class_logits, masked(features, bev, ggit).class_logits
        )


def test_attention_keep_equals_thresholded_area_downsampled_logits():
    gen = torch.Generator().manual_seed(0)
    embedding, pixel = torch.randn(2, 4, 8, generator=gen), torch.randn(2, 8, 16, 12, generator=gen)
    embedding[0, 0] = 0.0  # logits all 0: kept everywhere (sigmoid 0.5 is kept)
    embedding[1, 1] = 0.0
    pixel[1] = pixel[1].abs()
    embedding[1, 2] = -embedding[1, 2].abs()  # negative everywhere: empty set -> all kept
    keep = attention_keep(embedding, pixel, (4, 3))
    logits = F.avg_pool2d(mask_logits(embedding, pixel), kernel_size=4)  # (2, 4, 4, 3)
    expected = (logits >= 0).flatten(2)
    expected[1, 2] = True
    assert torch.equal(keep, expected)
    assert keep[0, 0].all()


def test_multi_head_attention_matches_explicit_formula_with_mask():
    torch.manual_seed(0)
    attn = MultiHeadAttention(8, 2, kv_dim=6).double()
    q, kv = torch.randn(1, 3, 8).double(), torch.randn(1, 5, 6).double()
    keep = torch.rand(1, 3, 5) > 0.4
    keep[:, :, 0] = True
    out = attn(q, kv, kv, keep)
    Q = attn.q_proj(q).view(1, 3, 2, 4).transpose(1, 2)
    K = attn.k_proj(kv).view(1, 5, 2, 4).transpose(1, 2)
    V = attn.v_proj(kv).view(1, 5, 2, 4).transpose(1, 2)
    scores = (Q @ K.transpose(-1, -2)) / 2.0  # sqrt(D = 4)
    scores = scores.masked_fill(~keep[:, None], float("-inf"))
    expected = (scores.softmax(-1) @ V).transpose(1, 2).reshape(1, 3, 8)
    torch.testing.assert_close(out, attn.out_proj(expected))


def test_split_levels():
    assert split_levels([2, 4, 8, 16], (8, 16, 32)) == ([2, 3], [0, 1], 1)
    assert split_levels([2, 4, 8, 16], (4, 8, 16)) == ([1, 2, 3], [0], 0)
    assert split_levels([2, 4, 8, 16], (32, 64)) == ([], [0, 1, 2, 3], 2)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"deform_strides": (8, 32)}, "deform_strides"),
        ({"deform_strides": (4, 16)}, "deform_strides"),
        ({"deform_strides": (16, 64)}, "deform_strides"),
        ({"layers": 4}, "multiple"),
        ({"hidden_dim": 30}, "divisible"),
        ({"pixel_dim": 18}, "divisible"),
        ({"num_queries": 0}, "num_queries"),
        ({"deform_strides": ()}, "deform_strides"),
    ],
)
def test_impossible_configs_are_rejected(change, message, tiny):
    with pytest.raises(ConfigError, match=message):
        tiny.build(**change)
