# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""The mask decoder of Co-Win (§3.3): pixel decoder, N learnable queries, heads after every layer.

In: the backbone's levels F1..F4, the encoder's BEV map ``(B, C, Y, X)`` and (AFN) the GGIT
tokens ``(B, T, C2)``. Out: `Predictions` of the last layer, ``class_logits (B, Q, K+1)`` and
``mask_embedding (B, Q, E)``, with the per-pixel embedding ``(B, E, Y, X)`` at the BEV map's
resolution; the masks are their product, which the decoder never forms (each one at 400 x 400 x 100
queries is 2 GFLOP and 64 MB): the loss samples the embedding at its points, inference calls
`Predictions.mask_logits`. ``aux`` holds the earlier predictions for deep supervision
(Mask2Former): the initial queries' first (``supervise_initial_queries``), then one per layer
but the last, all sharing the one pixel-embedding tensor; in eval mode it stays empty unless
``aux_in_eval``.

Two DETR-style training accelerators, each off by default (the paper is silent on both; issue
27's study decides): ``query_selection`` takes the initial queries from the best-scored memory
tokens instead of learnt embeddings (selection.py), and ``denoising`` feeds noised ground truth as
extra queries in training, whose predictions come back in ``Predictions.denoising``
(denoising.py).

Size choices (defaults; every one is a config field): 100 queries and a 256-wide decoder with 8
heads as the brief and Mask2Former; the pixel decoder's deformable encoder is 128 wide (8 heads,
4 points, 3 levels at strides 8, 16, 32: see pixel_decoder.py): 256 wide with a 1024 FFN would
cost four times the FLOPs of 128/512 on every one of its tokens; the per-pixel embedding
``mask_dim`` is 64, so each mask product at 400 x 400 with 100 queries is 2 GFLOP (128 would double
it, and the full-resolution FPN step with it).
"""

import dataclasses
from dataclasses import dataclass

import torch
from jaxtyping import Bool, Float
from torch import Tensor, nn

from cowin.config import require_at_least_one
from cowin.decoder.denoising import Denoiser, denoising_keep
from cowin.decoder.heads import MaskHeads, attention_keep
from cowin.decoder.pixel_decoder import PixelDecoder, flatten_map, sine_position, split_levels
from cowin.decoder.selection import gather_tokens, token_scores, top_tokens
from cowin.decoder.transformer import DecoderLayer
from cowin.errors import ConfigError, CowinError
from cowin.structures import DenoisingOutput, FeatureSpec, Predictions, Targets


@dataclass(frozen=True, kw_only=True)
class DecoderConfig:
    """The mask decoder's sizes (§3.3)."""

    num_queries: int = 100
    hidden_dim: int = 256
    heads: int = 8
    ffn_dim: int = 2048
    layers: int = 6  # a multiple of the memory levels: every memory level is visited equally often
    masked_attention: bool = False  # Mask2Former's option; the paper writes plain cross-attention
    use_ggit: bool = True  # GGIT cross-attention in every layer (when the encoder provides tokens)
    pixel_dim: int = 128
    pixel_heads: int = 8
    pixel_points: int = 4
    pixel_layers: int = 4
    pixel_ffn_dim: int = 512
    deform_strides: tuple[int, ...] = (8, 16, 32)  # the deformable levels (pixel_decoder.py)
    mask_dim: int = 64
    aux_in_eval: bool = False  # aux predictions only feed deep supervision: none in eval mode
    # Mask2Former also supervises the heads on the initial queries, before the first layer
    supervise_initial_queries: bool = True
    # Query selection (two-stage Deformable DETR arXiv 2010.04159, DINO arXiv 2203.03605, Mask
    # DINO arXiv 2206.02777; selection.py): the initial queries are the top num_queries memory
    # tokens by class score, their positions the tokens' own, and the first layer's reference
    # masks their prediction. Off: the paper is silent, and writes learnt queries (Mask2Former);
    # the convergence study's query_selection row: -0.6 mask AP50 on seed 0 (docs/results.md).
    # Needs supervise_initial_queries: that loss is what teaches the pixel decoder to propose.
    query_selection: bool = False
    # Denoising queries in training (DN-DETR arXiv 2203.01305, DINO, Mask DINO; denoising.py):
    # noised ground truth, reconstructed without matching. Off: the paper is silent; the
    # convergence study's denoising row: +1.7 mask AP50 on seed 0, -2.7 on seed 1: not kept.
    denoising: bool = False
    denoising_groups: int = 5  # DN-DETR's 5 groups (its ``scalar``)
    label_noise: float = 0.2  # DN-DETR's label flipping probability (``label_noise_scale``)
    box_noise: float = 0.4  # DN-DETR's centre shift and scaling λ1 = λ2 (``box_noise_scale``)

    @property
    def memory_levels(self) -> int:
        """Number of memory levels (= deformable levels), visited round-robin by the layers."""
        return len(self.deform_strides)


def check_decoder_config(cfg: DecoderConfig, strides: list[int]) -> None:
    """Reject impossible sizes before anything is built (``strides``: the backbone levels')."""
    positive = (
        "num_queries",
        "hidden_dim",
        "heads",
        "ffn_dim",
        "layers",
        "pixel_dim",
        "pixel_heads",
        "pixel_points",
        "pixel_layers",
        "pixel_ffn_dim",
        "mask_dim",
        "denoising_groups",
    )
    require_at_least_one(cfg, "model.decoder", positive)
    check_accelerators(cfg)
    if cfg.hidden_dim % cfg.heads:
        raise ConfigError(
            f"model.decoder.hidden_dim {cfg.hidden_dim} is not divisible by heads {cfg.heads}"
        )
    if cfg.pixel_dim % cfg.pixel_heads:
        raise ConfigError(
            f"model.decoder.pixel_dim {cfg.pixel_dim} is not divisible by "
            f"pixel_heads {cfg.pixel_heads}"
        )
    if not cfg.deform_strides:
        raise ConfigError("model.decoder.deform_strides must name at least one level")
    try:
        split_levels(strides, cfg.deform_strides)
    except ValueError as err:
        raise ConfigError(f"model.decoder.{err}") from None
    if cfg.layers % cfg.memory_levels:
        raise ConfigError(
            f"model.decoder.layers {cfg.layers} is not a multiple of the "
            f"{cfg.memory_levels} memory levels"
        )


def check_accelerators(cfg: DecoderConfig) -> None:
    """Query selection's and denoising's settings (checked whether or not they are on)."""
    if cfg.query_selection and not cfg.supervise_initial_queries:
        raise ConfigError(
            "model.decoder.query_selection needs model.decoder.supervise_initial_queries: the "
            "selected tokens' loss is what teaches the pixel decoder to propose (Mask DINO)"
        )
    for name in ("label_noise", "box_noise"):  # box_noise <= 1 keeps a centre inside its box
        if not 0.0 <= getattr(cfg, name) <= 1.0:
            raise ConfigError(f"model.decoder.{name} must lie in [0, 1], got {getattr(cfg, name)}")


@dataclass(frozen=True)
class QueryStart:
    """What the first layer takes: all queries, their positions, the mask embeddings of the
    prediction before it (masked attention's reference masks) and, with denoising queries, the
    self-attention's keep-mask and the instance count of every sample."""

    content: Float[Tensor, "B Q C"]
    pos: Float[Tensor, "_ Q C"]
    reference: Float[Tensor, "B Q E"]
    self_keep: Bool[Tensor, "B Q Q"] | None = None
    counts: tuple[int, ...] | None = None


def take(prediction: Predictions, queries: slice) -> Predictions:
    """The prediction of a slice of the queries (the pixel embedding shared)."""
    return Predictions(
        prediction.class_logits[:, queries],
        prediction.mask_embedding[:, queries],
        prediction.pixel_embedding,
    )


class MaskDecoder(nn.Module):
    """Pixel decoder + transformer decoder + heads: features -> `Predictions` (§3.3)."""

    def __init__(
        self,
        cfg: DecoderConfig,
        feature_specs: tuple[FeatureSpec, ...],
        bev_channels: int,
        ggit_dim: int | None,
        num_classes: int,
    ) -> None:
        super().__init__()
        check_decoder_config(cfg, [spec.stride for spec in feature_specs])
        self.cfg = cfg
        self.pixel_decoder = PixelDecoder(
            feature_specs,
            bev_channels,
            dim=cfg.pixel_dim,
            mask_dim=cfg.mask_dim,
            deform_strides=cfg.deform_strides,
            heads=cfg.pixel_heads,
            points=cfg.pixel_points,
            layers=cfg.pixel_layers,
            ffn_dim=cfg.pixel_ffn_dim,
        )
        self.memory_proj = nn.ModuleList(
            nn.Identity()
            if cfg.pixel_dim == cfg.hidden_dim
            else nn.Linear(cfg.pixel_dim, cfg.hidden_dim)
            for _ in range(cfg.memory_levels)
        )
        self.level_embed = nn.Parameter(torch.randn(cfg.memory_levels, cfg.hidden_dim) * 0.02)
        if not cfg.query_selection:  # learnt initial queries (Mask2Former)
            self.query_feat = nn.Parameter(torch.randn(cfg.num_queries, cfg.hidden_dim) * 0.02)
            self.query_pos = nn.Parameter(torch.randn(cfg.num_queries, cfg.hidden_dim) * 0.02)
        layer_ggit_dim = ggit_dim if cfg.use_ggit else None
        self.layers = nn.ModuleList(
            DecoderLayer(cfg.hidden_dim, cfg.heads, cfg.ffn_dim, layer_ggit_dim)
            for _ in range(cfg.layers)
        )
        self.heads = MaskHeads(cfg.hidden_dim, cfg.mask_dim, num_classes)
        self.denoiser = (
            Denoiser(
                cfg.hidden_dim,
                num_classes,
                groups=cfg.denoising_groups,
                label_noise=cfg.label_noise,
                box_noise=cfg.box_noise,
            )
            if cfg.denoising
            else None
        )

    def memory_tokens(
        self, maps: list[Float[Tensor, "B _C _Y _X"]]
    ) -> tuple[list[Float[Tensor, "B _S C"]], list[Float[Tensor, "1 _S C"]]]:
        """Flatten and project each memory level; its keys' position = sine + level embedding."""
        tokens = [proj(flatten_map(m)) for proj, m in zip(self.memory_proj, maps, strict=True)]
        pos = [
            (
                sine_position(m.shape[-2:], self.cfg.hidden_dim, m.device, t.dtype)
                + self.level_embed[i].to(t.dtype)
            )[None]
            for i, (m, t) in enumerate(zip(maps, tokens, strict=True))
        ]
        return tokens, pos

    def predict(
        self, queries: Float[Tensor, "B Q C"], pixel: Float[Tensor, "B E Y X"]
    ) -> Predictions:
        """The shared heads on one layer's queries; no dense mask (`Predictions.mask_logits`)."""
        class_logits, mask_embedding = self.heads(queries)
        return Predictions(class_logits, mask_embedding, pixel)

    def supervised(self, earlier: list[Predictions]) -> list[Predictions]:
        """The ``aux`` list out of the initial queries' and the layers' earlier predictions."""
        if not (self.training or self.cfg.aux_in_eval):
            return []
        return earlier if self.cfg.supervise_initial_queries else earlier[1:]

    def initial_queries(
        self,
        memory: list[Float[Tensor, "B _S C"]],
        memory_pos: list[Float[Tensor, "1 _S C"]],
        pixel: Float[Tensor, "B E Y X"],
    ) -> tuple[Predictions, QueryStart]:
        """The initial queries' prediction and the first layer's input: learnt queries
        (Mask2Former), or the top-scored memory tokens (``query_selection``, selection.py)."""
        B = pixel.shape[0]
        if not self.cfg.query_selection:
            queries = self.query_feat[None].expand(B, -1, -1)  # (B, Q, C)
            initial = self.predict(queries, pixel)
            return initial, QueryStart(queries, self.query_pos[None], initial.mask_embedding)
        tokens = torch.cat(memory, dim=1)  # (B, S, C): every level's tokens
        with torch.no_grad():  # the choice takes no gradient; the chosen tokens' values do
            index = top_tokens(token_scores(self.heads.classify(tokens)), self.cfg.num_queries)
        selected = gather_tokens(tokens, index)  # (B, Q, C)
        pos = gather_tokens(torch.cat(memory_pos, dim=1).expand(B, -1, -1), index)
        # the "encoder output" of Mask DINO: its loss (the initial queries' term) teaches the
        # pixel decoder to propose; its masks are the first layer's reference masks
        initial = self.predict(selected, pixel)
        # DINO / Mask DINO detach the queries fed to the first layer
        return initial, QueryStart(selected.detach(), pos, initial.mask_embedding)

    def with_denoising(
        self, start: QueryStart, targets: list[Targets] | None, pixel: Float[Tensor, "B E Y X"]
    ) -> QueryStart:
        """``start`` with the denoising queries after the matching ones (training only)."""
        if self.denoiser is None or not self.training:
            return start
        if targets is None:
            raise CowinError(
                "model.decoder.denoising needs the targets in training: model(points, targets)"
            )
        noised = self.denoiser(targets)  # content, pos: (B, R, C)
        B, Q, _ = start.content.shape
        dtype = start.content.dtype
        reference = self.heads(noised.content)[1]  # (B, R, E): their masks before layer 1
        return QueryStart(
            torch.cat([start.content, noised.content.to(dtype)], dim=1),  # (B, Q+R, C)
            torch.cat([start.pos.expand(B, -1, -1), noised.pos.to(start.pos.dtype)], dim=1),
            torch.cat([start.reference, reference.to(start.reference.dtype)], dim=1),
            denoising_keep(Q, self.cfg.denoising_groups, noised.counts, pixel.device),
            noised.counts,
        )

    def assemble(
        self, initial: Predictions, outputs: list[Predictions], counts: tuple[int, ...] | None
    ) -> Predictions:
        """The last layer's `Predictions` of the matching queries, with ``aux`` and (denoising)
        the denoising queries' predictions after every layer."""
        if counts is None:
            *earlier, last = [initial, *outputs]
            return dataclasses.replace(last, aux=self.supervised(earlier))
        Q = self.cfg.num_queries
        *earlier, last = [initial, *(take(p, slice(None, Q)) for p in outputs)]
        noised = [take(p, slice(Q, None)) for p in outputs]
        denoising = DenoisingOutput(noised, self.cfg.denoising_groups, counts)
        return dataclasses.replace(last, aux=self.supervised(earlier), denoising=denoising)

    def forward(
        self,
        features: list[Float[Tensor, "B _C _Y _X"]],
        bev: Float[Tensor, "B C Y X"],
        ggit: Float[Tensor, "B T C2"] | None,
        targets: list[Targets] | None = None,
    ) -> Predictions:
        """``targets``: the ground truth, which the denoising queries need in training."""
        memory_maps, pixel = self.pixel_decoder(features, bev)  # coarsest first; (B, E, Y, X)
        memory, memory_pos = self.memory_tokens(memory_maps)
        shapes = [(m.shape[-2], m.shape[-1]) for m in memory_maps]
        L = len(memory)
        initial, start = self.initial_queries(memory, memory_pos, pixel)
        start = self.with_denoising(start, targets, pixel)
        queries, reference, outputs = start.content, start.reference, []
        for i, layer in enumerate(self.layers):
            keep = None
            if self.cfg.masked_attention:  # each layer's mask comes from the prediction before it
                keep = attention_keep(reference, pixel, shapes[i % L])
            queries = layer(
                queries, start.pos, memory[i % L], memory_pos[i % L], ggit, keep, start.self_keep
            )
            outputs.append(self.predict(queries, pixel))
            reference = outputs[-1].mask_embedding
        return self.assemble(initial, outputs, start.counts)
