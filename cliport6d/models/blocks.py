"""Convolutional building blocks shared by the spatial and semantic streams.

The bottleneck blocks follow the Transporter / CLIPort ResNets (1x1 -> 3x3 -> 1x1 with a residual);
normalisation is chosen by name so a config can switch it for every block at once.
"""

from __future__ import annotations

import contextlib
import weakref
from typing import Iterator

import torch
import torch.nn as nn
import torch.nn.functional as F

NORMS = ("none", "batch", "group")


class _Windows(torch.autograd.Function):
    """``(N, H, W, C)`` -> ``(N, Ho, Wo, k*k*C)``: the zero-padded ``k x k`` window under each output
    position, taps in (row, column) order. Autograd's own backward of pad + slice + cat makes a
    padded-size zero tensor per tap; this one adds every tap into a single buffer."""

    @staticmethod
    def forward(ctx, xh: torch.Tensor, k: int, stride: int, padding: int) -> torch.Tensor:
        n, h, w, c = xh.shape
        ho, wo = (h + 2 * padding - k) // stride + 1, (w + 2 * padding - k) // stride + 1
        ctx.geometry = (xh.shape, k, stride, padding, ho, wo)
        xp = F.pad(xh, (0, 0, padding, padding, padding, padding)) if padding else xh
        return torch.cat([xp[:, i:i + stride * (ho - 1) + 1:stride, j:j + stride * (wo - 1) + 1:stride]
                          for i in range(k) for j in range(k)], dim=3)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (n, h, w, c), k, stride, padding, ho, wo = ctx.geometry
        gp = grad.new_zeros(n, h + 2 * padding, w + 2 * padding, c)
        for t in range(k * k):
            i, j = divmod(t, k)
            gp[:, i:i + stride * (ho - 1) + 1:stride, j:j + stride * (wo - 1) + 1:stride] += grad[..., t * c:(t + 1) * c]
        return gp[:, padding:padding + h, padding:padding + w].contiguous(), None, None, None


def conv2d_as_matmul(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, stride: int,
                     padding: int) -> torch.Tensor:
    """A convolution computed as one matmul over the ``k*k`` shifted windows of ``x``.

    ``x`` (N, C, H, W), ``weight`` (O, C, k, k) -> (N, O, Ho, Wo) in channels_last memory. The same
    sums as ``F.conv2d`` in another order; under autocast it runs in the autocast dtype.
    """
    o, c, k, _ = weight.shape
    if torch.is_autocast_enabled(x.device.type):
        dtype = torch.get_autocast_dtype(x.device.type)
        x, weight = x.to(dtype), weight.to(dtype)
        bias = None if bias is None else bias.to(dtype)
    windows = _Windows.apply(x.permute(0, 2, 3, 1), k, stride, padding)  # NHWC: free for channels_last x
    n, ho, wo, _ = windows.shape
    # Taps are (k, k, C)-ordered, a channels_last weight's own memory order (CLIPort6D keeps its
    # weights channels_last), so the weight and its gradient need no copy. linear, not
    # windows @ w2d.t(): its weight gradient comes out (O, k*k*C)-contiguous, with no transposing
    # copy of the (up to 75 MB) weight either.
    w2d = weight.permute(0, 2, 3, 1).reshape(o, k * k * c)
    out = F.linear(windows.reshape(n * ho * wo, k * k * c), w2d, bias)
    return out.view(n, ho, wo, o).permute(0, 3, 1, 2)


# Registries of the active recast_saved_weights() contexts: data pointer of an autocast weight copy
# -> (a weak reference to that copy, its fp32 parameter).
_RECAST: list[dict[int, tuple[weakref.ref, nn.Parameter]]] = []


@contextlib.contextmanager
def recast_saved_weights() -> Iterator[None]:
    """Training forward passes inside keep no autocast copy of a :class:`Conv2d` weight for backward.

    Autograd saves the bf16 copy each convolution used, so a bf16 step holds a half-size duplicate
    of every weight until that layer's backward (~0.2 GB per CLIPort network at full size). Here a
    saved copy is replaced by a note of its parameter, and backward casts the fp32 weight again:
    the same bits, because a parameter changes only after its own gradient exists (the
    in-backward optimiser steps it then) and a layer's backward runs before that.
    """
    casts: dict[int, tuple[weakref.ref, nn.Parameter]] = {}

    def pack(t: torch.Tensor):
        hit = casts.get(t.untyped_storage().data_ptr())
        # the copy still alive means the pointer is still its storage (not a later tensor's)
        if hit is None or hit[0]() is None:
            return t
        return hit[1], hit[1]._version, t.dtype, t.size(), t.stride(), t.storage_offset()

    def unpack(packed):
        if isinstance(packed, torch.Tensor):
            return packed
        param, version, dtype, size, stride, offset = packed
        if param._version != version:  # what autograd itself would refuse for a saved tensor
            raise RuntimeError(f"a weight of shape {tuple(param.shape)} was modified in place between the forward "
                               f"pass and its backward; its bf16 copy cannot be recast")
        return param.detach().to(dtype).as_strided(size, stride, offset)

    _RECAST.append(casts)
    try:
        with torch.autograd.graph.saved_tensors_hooks(pack, unpack):
            yield
    finally:
        _RECAST.pop()


class Conv2d(nn.Conv2d):
    """``nn.Conv2d`` that runs weight-heavy convolutions as a matmul (:func:`conv2d_as_matmul`).

    oneDNN's direct convolution is fast on large maps, but on small maps with many channels (the
    semantic decoder's 2048 -> 1024 3x3 conv on the 2 x 2 CLIP map of 36 query crops) its backward
    runs at a few percent of the machine's matmul rate: forward + backward at 16 GFLOP/s in bf16
    against 174 as a matmul on 2 cores (``benchmarks/bench_conv.py``). The matmul path is taken
    when its window matrix is no larger than the weight (output positions
    ``N*Ho*Wo <= out_channels*k*k``), which is where it wins. State-dict keys are ``nn.Conv2d``'s, so checkpoints do not depend on the path.

    Without autograd (inference, and the frozen CLIP tower in training) the weight's autocast copy
    is kept until the weight changes (its version counter) or training mode is set: casting every
    fp32 weight on every call costs a bf16 model at batch 1 more memory traffic than its matmuls.
    """

    _cast: tuple[tuple, torch.Tensor] | None = None

    def train(self, mode: bool = True) -> "Conv2d":
        if mode:
            # the version key already rules out a stale copy; training casts afresh every step
            # (the weights change), so a kept copy would only hold memory
            self._cast = None
        return super().train(mode)

    def autocast_weight(self, x: torch.Tensor) -> torch.Tensor:
        """The weight as the convolution will use it: in autocast's dtype when autocast is on."""
        if not torch.is_autocast_enabled(x.device.type):
            return self.weight
        dtype = torch.get_autocast_dtype(x.device.type)
        if torch.is_grad_enabled() or torch.compiler.is_compiling():
            # compiled graphs fold the cast themselves (inductor freezing); the cache would break the graph
            weight = self.weight.to(dtype)
            if _RECAST and weight is not self.weight and not torch.compiler.is_compiling():
                _RECAST[-1][weight.untyped_storage().data_ptr()] = (weakref.ref(weight), self.weight)
            return weight
        key = (dtype, self.weight.data_ptr(), self.weight._version)
        if self._cast is None or self._cast[0] != key:
            self._cast = (key, self.weight.detach().to(dtype))
        return self._cast[1]

    def matmul_path(self, x: torch.Tensor) -> bool:
        k, s = self.kernel_size[0], self.stride[0]
        if not (self.kernel_size == (k, k) and self.stride == (s, s) and self.padding == (k // 2, k // 2)
                and self.dilation == (1, 1) and self.groups == 1 and self.padding_mode == "zeros"):
            return False
        positions = x.shape[0] * ((x.shape[2] - 1) // s + 1) * ((x.shape[3] - 1) // s + 1)
        return positions <= self.out_channels * k * k

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        weight = self.autocast_weight(x)
        if self.matmul_path(x):
            return conv2d_as_matmul(x, weight, self.bias, self.stride[0], self.padding[0])
        return self._conv_forward(x, weight, self.bias)


def make_norm(norm: str, channels: int) -> nn.Module:
    """``none`` (CLIPort's default ``batchnorm: False``), ``batch`` or ``group`` (8 groups or fewer)."""
    if norm == "none":
        return nn.Identity()
    if norm == "batch":
        return nn.BatchNorm2d(channels)
    if norm == "group":
        groups = next(g for g in (8, 4, 2, 1) if channels % g == 0)
        return nn.GroupNorm(groups, channels)
    raise ValueError(f"unknown norm {norm!r}; expected one of {NORMS}")


class Subsample(nn.Module):
    """Every ``stride``-th row and column (what a 1x1 conv with that stride reads)."""

    def __init__(self, stride: int) -> None:
        super().__init__()
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.stride == 1 else x[:, :, :: self.stride, :: self.stride]


class Bottleneck(nn.Module):
    """1x1 -> 3x3 (stride) -> 1x1 with a residual; CLIPort's ``ConvBlock`` (``project=True``) or
    ``IdentityBlock`` (``project=False``, which needs ``in_ch == out_ch`` and stride 1)."""

    def __init__(self, in_ch: int, mid_ch: int, out_ch: int, stride: int = 1, norm: str = "none",
                 final_relu: bool = True, project: bool = True) -> None:
        super().__init__()
        if not project and (in_ch != out_ch or stride != 1):
            raise ValueError("an identity block needs in_ch == out_ch and stride 1")
        self.body = nn.Sequential(
            Conv2d(in_ch, mid_ch, 1, bias=False), make_norm(norm, mid_ch), nn.ReLU(inplace=True),
            Conv2d(mid_ch, mid_ch, 3, stride=stride, padding=1, bias=False), make_norm(norm, mid_ch), nn.ReLU(inplace=True),
            Conv2d(mid_ch, out_ch, 1, bias=False), make_norm(norm, out_ch),
        )
        # CLIPort's shortcut is a stride-2 1x1 conv; subsampling first and a stride-1 1x1 conv is the
        # same map, and sidesteps a oneDNN crash (torch 2.14 CPU, channels_last, e.g. 8 -> 16
        # channels) in the strided 1x1 conv's weight gradient.
        self.shortcut = (
            nn.Sequential(Subsample(stride), Conv2d(in_ch, out_ch, 1, bias=False), make_norm(norm, out_ch))
            if project else nn.Identity()
        )
        self.final_relu = final_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.body(x) + self.shortcut(x)
        return F.relu(out) if self.final_relu else out


def stage(in_ch: int, out_ch: int, stride: int = 1, norm: str = "none", final_relu: bool = True) -> nn.Sequential:
    """A projecting block then an identity block: one level of the Transporter ResNet."""
    return nn.Sequential(
        Bottleneck(in_ch, out_ch, out_ch, stride=stride, norm=norm),
        Bottleneck(out_ch, out_ch, out_ch, norm=norm, final_relu=final_relu, project=False),
    )


class DoubleConv(nn.Module):
    """(3x3 conv -> norm -> ReLU) x 2, the U-Net block CLIPort's semantic decoder uses."""

    def __init__(self, in_ch: int, out_ch: int, mid_ch: int, norm: str = "none") -> None:
        super().__init__()
        self.net = nn.Sequential(
            Conv2d(in_ch, mid_ch, 3, padding=1, bias=False), make_norm(norm, mid_ch), nn.ReLU(inplace=True),
            Conv2d(mid_ch, out_ch, 3, padding=1, bias=False), make_norm(norm, out_ch), nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def init_weights(module: nn.Module) -> None:
    """He-normal convolutions and zero-initialised residual branches, for every block in ``module``.

    PyTorch's default conv init (kaiming-uniform with a = sqrt(5)) shrinks activations ~2.4x per
    level: without normalisation (CLIPort's default) a fresh 40-layer stream outputs ~1e-5 and
    training sits on a plateau. With the last conv of each residual branch at zero, every block
    starts as its shortcut, so the signal keeps its scale through the whole stream (Goyal et al.
    2017, torchvision's ``zero_init_residual``).
    """
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    for m in module.modules():
        if isinstance(m, Bottleneck):
            nn.init.zeros_(m.body[-2].weight)


def resize_to(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize of ``(N, C, h, w)`` to ``size`` (a no-op when it already matches).

    Decoders upsample to the exact size of the encoder level they meet rather than by a fixed x2,
    so map sizes that are not multiples of the total stride still line up.
    """
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)
