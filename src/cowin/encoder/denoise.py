"""Multi-scale dilated denoising of a feature plane (§3.1, "Multi-Scale Denoising").

``X_denoised = F_fusion(F_dil=1(X), F_dil=2(X), F_dil=4(X)) + X`` on a ``(B, C, R, S)`` plane;
each branch is a 3 x 3 convolution with the given dilation, BatchNorm and ReLU (§3.1 leaves F_dil
open), the fusion a 1 x 1 convolution over the concatenated branches followed by BatchNorm.
"""

import torch
import torch.nn.functional as F
from jaxtyping import Float
from torch import Tensor, nn
from torch.nn.utils.fusion import fuse_conv_bn_weights


class ConvBn(nn.Module):
    """Convolution (same size, no bias), BatchNorm, optional ReLU.

    In eval mode the BatchNorm is folded into the convolution's weights: one pass over the plane
    instead of two (the planes are up to 400 x 400 and this CPU is memory-bound there).
    """

    def __init__(
        self, in_channels: int, out_channels: int, *, kernel: int = 3, dilation: int = 1,
        relu: bool = True,
    ) -> None:  # fmt: skip
        super().__init__()
        padding = dilation * (kernel // 2)
        self.conv = nn.Conv2d(in_channels, out_channels, kernel, padding=padding,
                              dilation=dilation, bias=False)  # fmt: skip
        self.bn = nn.BatchNorm2d(out_channels)
        self.relu = relu

    def forward(self, x: Float[Tensor, "B C _R _S"]) -> Float[Tensor, "B _C2 _R _S"]:
        if self.training:
            out = self.bn(self.conv(x))
        else:
            bn = self.bn
            weight, bias = fuse_conv_bn_weights(
                self.conv.weight, None, bn.running_mean, bn.running_var, bn.eps, bn.weight, bn.bias
            )
            out = F.conv2d(x, weight, bias, padding=self.conv.padding, dilation=self.conv.dilation)
        return F.relu(out, inplace=True) if self.relu else out


class DilatedDenoiser(nn.Module):
    """Parallel dilated 3 x 3 branches, a 1 x 1 fusion and a residual connection (§3.1)."""

    def __init__(self, channels: int, dilations: tuple[int, ...] = (1, 2, 4)) -> None:
        super().__init__()
        self.branches = nn.ModuleList(ConvBn(channels, channels, dilation=d) for d in dilations)
        self.fusion = ConvBn(channels * len(dilations), channels, kernel=1, relu=False)

    def forward(self, x: Float[Tensor, "B C _R _S"]) -> Float[Tensor, "B C _R _S"]:
        branches = torch.cat([branch(x) for branch in self.branches], dim=1)  # (B, 3C, R, S)
        return self.fusion(branches) + x
