# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""The tri-plane projection branches of the AFN (§3.1, "Multi-Perspective Feature Extraction").

Reading of ``Conv_XZ(P_roi)`` (paper-notes, §3.1): voxel embeddings ``(V, C)`` are max- (or mean-)
pooled over the missing axis onto three dense planes, each gets a 3 x 3 convolution:

* XY ``(B, C, Y, X)``: pooled over z, indexed (y, x), no modulation (the paper's F^XY);
* XZ ``(B, C, Z, X)``: pooled over y, indexed (z, x), x ``1 + mean(sin(alpha z), cos(alpha x))``;
* YZ ``(B, C, Z, Y)``: pooled over x, indexed (z, y), x ``1 + mean(sin(alpha z), cos(alpha y))``;

where z, x, y are the metric centres of each plane cell and alpha is learnable (one scalar per plane
as in the paper, or one per channel). Each plane is then denoised (`DilatedDenoiser`) and gathered
back at every voxel: the voxel (b, z, y, x) reads XY at (y, x), XZ at (z, x) and YZ at (z, y).
"""

from typing import Literal

import torch
from jaxtyping import Float, Int
from torch import Tensor, nn

from cowin.encoder.denoise import ConvBn, DilatedDenoiser
from cowin.encoder.voxelize import scatter_to_plane


def trig_modulation(
    alpha: Float[Tensor, " _A"], heights: Float[Tensor, " Z"], lengths: Float[Tensor, " _S"]
) -> Float[Tensor, "_A Z _S"]:
    """``1 + mean(sin(alpha z), cos(alpha u))`` at every (z, u) cell of a side plane (§3.1)."""
    alpha = alpha.view(-1, 1, 1)
    return 1.0 + 0.5 * (torch.sin(alpha * heights.view(1, -1, 1)) + torch.cos(alpha * lengths))


def _centres(low: float, size: float, count: int) -> Tensor:
    return low + (torch.arange(count, dtype=torch.float32) + 0.5) * size


class PlaneBranch(nn.Module):
    """One plane: 3 x 3 conv + BN + ReLU, the optional trigonometric modulation, the denoiser.

    ``heights`` / ``lengths`` are the metric cell centres along the plane's rows (z) and columns
    (x or y); ``None`` for the XY plane, which is not modulated (§3.1 writes F^XY = Conv_XY(P_roi)).
    """

    def __init__(
        self, *, in_channels: int, out_channels: int, denoise: bool,
        heights: Tensor | None = None, lengths: Tensor | None = None,
        alpha_shape: Literal["scalar", "per_channel"] = "scalar", alpha_init: float = 0.5,
    ) -> None:  # fmt: skip
        super().__init__()
        self.conv = ConvBn(in_channels, out_channels)
        self.denoise = DilatedDenoiser(out_channels) if denoise else nn.Identity()
        self.alpha: nn.Parameter | None = None
        if heights is not None and lengths is not None:
            count = out_channels if alpha_shape == "per_channel" else 1
            self.alpha = nn.Parameter(torch.full((count,), alpha_init))
            self.register_buffer("heights", heights, persistent=False)
            self.register_buffer("lengths", lengths, persistent=False)

    def forward(self, plane: Float[Tensor, "B C _R _S"]) -> Float[Tensor, "B _C2 _R _S"]:
        features = self.conv(plane)
        if self.alpha is not None:
            modulation = trig_modulation(self.alpha, self.heights, self.lengths)  # (A, Z, S)
            features = features * modulation.to(features.dtype)  # keep bf16 under autocast
        return self.denoise(features)


class TriPlaneProjection(nn.Module):
    """Voxel embeddings -> XY, XZ, YZ planes -> conv/modulation/denoise -> per-voxel features."""

    def __init__(
        self, *, in_channels: int, out_channels: int, grid_shape: tuple[int, int, int],
        low: tuple[float, float, float], voxel_size: tuple[float, float, float],
        use_side_planes: bool, denoise: bool, pool: Literal["max", "mean"],
        alpha_shape: Literal["scalar", "per_channel"], alpha_init: float,
    ) -> None:  # fmt: skip
        super().__init__()
        Z, Y, X = grid_shape
        self.grid_shape = grid_shape
        self.pool = pool
        z_centres = _centres(low[2], voxel_size[2], Z)
        side = {"in_channels": in_channels, "out_channels": out_channels, "denoise": denoise,
                "alpha_shape": alpha_shape, "alpha_init": alpha_init}  # fmt: skip
        self.xy = PlaneBranch(in_channels=in_channels, out_channels=out_channels, denoise=denoise)
        self.xz: PlaneBranch | None = None
        self.yz: PlaneBranch | None = None
        if use_side_planes:
            x_centres = _centres(low[0], voxel_size[0], X)
            y_centres = _centres(low[1], voxel_size[1], Y)
            self.xz = PlaneBranch(heights=z_centres, lengths=x_centres, **side)
            self.yz = PlaneBranch(heights=z_centres.clone(), lengths=y_centres, **side)

    def _plane(
        self, branch: PlaneBranch, embedded: Tensor, b: Tensor, rows: Tensor, cols: Tensor,
        batch_size: int, shape: tuple[int, int],
    ) -> Tensor:  # fmt: skip
        plane = scatter_to_plane(embedded, b, rows, cols, batch_size, shape, self.pool)
        plane = branch(plane)  # (B, C', R, S)
        return plane.permute(0, 2, 3, 1)[b, rows, cols]  # gather (B, R, S, C') at voxels -> (V, C')

    def forward(
        self, embedded: Float[Tensor, "V C"], coords: Int[Tensor, "V 4"], batch_size: int
    ) -> list[Float[Tensor, "V _C2"]]:
        """Per-voxel features of each plane: ``[XY]`` or ``[XZ, YZ, XY]``."""
        Z, Y, X = self.grid_shape
        b, z, y, x = coords.unbind(1)
        planes = []
        if self.xz is not None and self.yz is not None:
            planes.append(self._plane(self.xz, embedded, b, z, x, batch_size, (Z, X)))
            planes.append(self._plane(self.yz, embedded, b, z, y, batch_size, (Z, Y)))
        planes.append(self._plane(self.xy, embedded, b, y, x, batch_size, (Y, X)))
        return planes
