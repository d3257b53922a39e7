"""Transport (place): a rotated query crop cross-correlated with key features over the whole map.

Rotation convention (the one :mod:`cliport6d.geometry` defines): rotation index ``r`` is a world
yaw change of ``+2 pi r / n_rotations`` about +z. With rows along +y and columns along +x a
rotation of the world is the same rotation of ``(col, row)`` offsets, so query ``r`` samples the
source map at ``pivot + R(-theta_r) @ (dcol, drow)``: an object seen in the crop matches, at
rotation ``r``, the same object turned by ``theta_r`` elsewhere on the map.

All rotations are produced by one ``grid_sample`` call (the ``n_rotations`` sampling grids are
stacked along the output height) and correlated in one batched operation:

* ``fft`` (default): ``irfft2(rfft2(key) * conj(rfft2(query)))`` summed over channels; O(HW log HW),
  with a hand-written backward (:class:`_FFTCorrelation`) that works through the queries in chunks;
* ``unfold``: one batched matmul of the flattened queries with unfolded key windows (in row chunks
  to bound memory);
* ``conv``: ``F.conv2d`` with the queries as a grouped kernel, as CLIPort does (the baseline).

``query_microbatch`` bounds training memory, exactly: the query network runs on that many crops at
a time, each micro-batch's activations recomputed in its backward (activation checkpointing), so
one micro-batch's are alive instead of all ``n_rotations`` crops'; it costs one more query forward.

``query_rotation`` chooses what is rotated: ``input`` (exact, CLIPort: the query network runs on
each rotated RGB-D crop) or ``features`` (an approximation: the query network runs once on a wider
unrotated crop and its output features are rotated; ~n_rotations times cheaper, but the network is
not rotation-equivariant, so the rotated kernels differ from those of rotated inputs).

``query_frame`` chooses the crop's frame: ``world`` (Transporter's: the crop as the map shows it;
rotation index ``r`` is the yaw *change* from the pivot keypoint) or ``gripper`` (the crop turned
by minus the pivot keypoint's yaw, so the query network sees the held object as the fingers hold
it; rotation index ``r`` is then the keypoint's own yaw bin). Transporter's suction pick has no yaw,
so its world-frame crop is the gripper's frame; with a parallel gripper's pick yaw the world frame
makes the transport's target a difference of two rounded yaws, round(place) - round(pick), where
a correlation reads the rounded turn between object and target (docs/models.md). With
``features`` the query network then sees every crop in the fingers' frame and can fix features to
their axis, which rotated crops (``input``) cannot.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import torch.utils.checkpoint

from cliport6d.geometry import bin_to_yaw
from cliport6d.models.streams import ClipFeatures, StreamNet

CORRELATIONS = ("fft", "unfold", "conv")
QUERY_ROTATIONS = ("input", "features")
QUERY_FRAMES = ("world", "gripper")
UNFOLD_CHUNK_BYTES = 128 * 2**20  # working-set bound per row chunk of the unfold correlation
FFT_CHUNK_BYTES = 4 * 2**20  # spectra of one chunk of queries in the fft correlation


def rotation_angles(n_rotations: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """``(n_rotations,)`` yaw of each rotation index in radians (geometry's bins, wrapped to [-pi, pi))."""
    return torch.as_tensor(bin_to_yaw(np.arange(n_rotations), n_rotations), dtype=torch.float32, device=device)


def rotated_crops(img: torch.Tensor, centers: torch.Tensor, angles: torch.Tensor, size: int) -> torch.Tensor:
    """Square crops of ``img (N, C, H, W)`` around ``centers (N, 2)`` (row, col) cells, one per angle
    of ``angles`` (R,) (shared) or (N, R) (per crop).

    Returns ``(N, R, C, size, size)``; crop pixel ``(size // 2, size // 2)`` is the centre cell, and
    crop ``r`` samples ``centre + R(-angles[..., r]) @ (dcol, drow)`` bilinearly, zeros outside the map.
    """
    n, c, h, w = img.shape
    r = angles.shape[-1]
    off = torch.arange(size, device=img.device, dtype=torch.float32) - size // 2
    dy, dx = torch.meshgrid(off, off, indexing="ij")  # (size, size): row and column offsets
    cos, sin = angles.cos()[..., None, None], angles.sin()[..., None, None]
    src_dx = cos * dx + sin * dy  # R(-theta) @ (dx, dy)
    src_dy = -sin * dx + cos * dy
    centers = centers.to(torch.float32)
    col = centers[:, 1, None, None, None] + src_dx  # (N, R, size, size)
    row = centers[:, 0, None, None, None] + src_dy
    # grid_sample's normalised coordinates (align_corners=False): pixel i spans [i, i + 1).
    grid = torch.stack([(col + 0.5) * (2.0 / w) - 1.0, (row + 0.5) * (2.0 / h) - 1.0], dim=-1)
    out = F.grid_sample(img, grid.reshape(n, r * size, size, 2).to(img.dtype), mode="bilinear",
                        padding_mode="zeros", align_corners=False)
    return out.reshape(n, c, r, size, size).transpose(1, 2)


def _fast_size(n: int) -> int:
    """Smallest integer >= n whose prime factors are 2, 3, 5, 7 (sizes pocketfft/cuFFT do fastest)."""
    while True:
        m = n
        for p in (2, 3, 5, 7):
            while m % p == 0:
                m //= p
        if m == 1:
            return n
        n += 1


def _pad_key(key: torch.Tensor, h: int, w: int, size: tuple[int, int] | None = None) -> torch.Tensor:
    """Zero-pad ``(..., H, W)`` so window ``(y, x)`` of an ``h x w`` kernel is centred on cell (y, x)."""
    hh, ww = key.shape[-2:]
    out_h, out_w = size or (hh + h - 1, ww + w - 1)
    return F.pad(key, (w // 2, out_w - ww - w // 2, h // 2, out_h - hh - h // 2))


def correlate(key: torch.Tensor, kernel: torch.Tensor, index: torch.Tensor, method: str = "fft") -> torch.Tensor:
    """Cross-correlate queries with their sample's key map.

    ``key (B, C, H, W)``, ``kernel (N, R, C, h, w)``, ``index (N,)`` the sample of each query ->
    ``(N, R, H, W)`` with ``out[n, r, y, x] = sum_{c,i,j} key[index[n], c, y + i - h//2, x + j - w//2]
    * kernel[n, r, c, i, j]`` (zero outside the map). Always computed in float32 (autocast off).
    """
    with torch.autocast(key.device.type, enabled=False):
        # Dense NCHW: the streams hand over channels-last maps, which send F.conv2d with a 64 x 64
        # kernel down a path ~20x slower (and the FFT and unfold gain nothing from them).
        return _correlate(key.float().contiguous(), kernel.float().contiguous(), index, method)


def _correlate(key: torch.Tensor, kernel: torch.Tensor, index: torch.Tensor, method: str) -> torch.Tensor:
    b, c, hh, ww = key.shape
    n, r, _, h, w = kernel.shape
    if method == "fft":
        return _FFTCorrelation.apply(key, kernel, index)
    padded = _pad_key(key[index], h, w)  # (N, C, H + h - 1, W + w - 1)
    if method == "conv":
        out = F.conv2d(padded.reshape(1, n * c, *padded.shape[-2:]), kernel.reshape(n * r, c, h, w), groups=n)
        return out.reshape(n, r, hh, ww)
    if method == "unfold":
        q = kernel.reshape(n, r, c * h * w)
        rows = max(1, UNFOLD_CHUNK_BYTES // (4 * c * h * w * ww * n))
        chunks = []
        for y0 in range(0, hh, rows):
            y1 = min(hh, y0 + rows)
            windows = F.unfold(padded[:, :, y0:y1 + h - 1], (h, w))  # (N, C*h*w, (y1 - y0) * W)
            chunks.append(torch.bmm(q, windows).reshape(n, r, y1 - y0, ww))
        return torch.cat(chunks, dim=2)
    raise ValueError(f"unknown correlation {method!r}; expected one of {CORRELATIONS}")


def _chunks(n: int, bytes_per_query: int) -> list[slice]:
    step = max(1, FFT_CHUNK_BYTES // max(1, bytes_per_query))
    return [slice(i, min(n, i + step)) for i in range(0, n, step)]


class _FFTCorrelation(torch.autograd.Function):
    """:func:`correlate` by FFT, ``key (B, C, H, W)``, ``kernel (N, R, C, h, w)``, ``index (N,)`` ->
    ``(N, R, H, W)``, in float32.

    Autograd through ``rfft2`` / ``einsum`` / ``irfft2`` keeps every query's zero-padded kernel and
    spectrum (N x R x C maps of the padded size: 230 MB per step for the 6-DoF CPU model) and spends
    most of a step filling, permuting and page-faulting them. Here the queries go through in chunks
    of about ``FFT_CHUNK_BYTES`` of spectra (small enough to be reused from cache and the allocator),
    the kernels' spectra are recomputed in backward rather than kept, and the gradients use the
    correlation identities on the padded grid ``L >= H + h - 1``
    (no wrap-around): with ``Kp`` the padded key, ``Q`` a kernel and ``G`` the padded output gradient,
    ``dQ = irfft2(F(Kp) conj(F(G)))[:h, :w]`` and ``dKp = irfft2(sum F(G) F(Q))``. The same sums
    as the autograd version, in another order (agreement to float32 rounding; tests/test_models.py).
    """

    @staticmethod
    def forward(ctx, key: torch.Tensor, kernel: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        _, c, hh, ww = key.shape
        n, r, _, h, w = kernel.shape
        size = (_fast_size(hh + h - 1), _fast_size(ww + w - 1))
        fk = torch.fft.rfft2(_pad_key(key, h, w, size))  # (B, C, Hf, Wf/2+1)
        out = key.new_empty(n, r, hh, ww)
        per_query = r * c * size[0] * (size[1] // 2 + 1) * 8
        for part in _chunks(n, per_query):
            fq = torch.fft.rfft2(kernel[part], s=size)  # (n, R, C, Hf, Wf/2+1)
            fkn = fk[index[part]]
            prod = fkn[:, None, 0] * fq[:, :, 0].conj()
            for ch in range(1, c):
                prod += fkn[:, None, ch] * fq[:, :, ch].conj()
            out[part] = torch.fft.irfft2(prod, s=size)[..., :hh, :ww]
        ctx.save_for_backward(fk, kernel, index)
        ctx.geometry = (size, hh, ww)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        fk, kernel, index = ctx.saved_tensors
        size, hh, ww = ctx.geometry
        n, r, c, h, w = kernel.shape
        need_key, need_kernel = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        grad = grad.contiguous()
        grad_fk = torch.zeros_like(fk) if need_key else None
        grad_kernel = kernel.new_empty(kernel.shape) if need_kernel else None
        per_query = r * c * size[0] * (size[1] // 2 + 1) * 8
        for part in _chunks(n, per_query):
            fg = torch.fft.rfft2(grad[part], s=size)  # (n, R, Hf, Wf/2+1): the output gradient, padded
            if need_key:
                fq = torch.fft.rfft2(kernel[part], s=size)
                grad_fk.index_add_(0, index[part], torch.einsum("nryx,nrcyx->ncyx", fg, fq))
                del fq
            if need_kernel:
                cross = fk[index[part]][:, None] * fg[:, :, None].conj()  # (n, R, C, Hf, Wf/2+1)
                grad_kernel[part] = torch.fft.irfft2(cross, s=size)[..., :h, :w]
        grad_key = None
        if need_key:
            kp = torch.fft.irfft2(grad_fk, s=size)
            grad_key = kp[..., h // 2:h // 2 + hh, w // 2:w // 2 + ww].contiguous()
        return grad_key, grad_kernel, None


def wide_crop_size(crop_size: int, multiple: int = 32) -> int:
    """Side of an unrotated crop that contains every rotation of a ``crop_size`` crop (plus one
    pixel for bilinear sampling), rounded up to the streams' total stride."""
    return multiple * math.ceil((crop_size * math.sqrt(2.0) + 2) / multiple)


class Queries(NamedTuple):
    """The query network's output for N crops: ``kernels (N, R, kernel_dim, crop, crop)``, one per
    rotation, and ``context (N, R, head_dim)``, the head channels pooled over each rotated crop."""

    kernels: torch.Tensor
    context: torch.Tensor


class Transport(nn.Module):
    """Key network on the whole map, query network on crops around the previous keypoint.

    Output channels of both networks: ``kernel_dim`` correlated channels, then ``head_dim`` features
    for the 6-DoF heads (read from the key at the chosen cell and pooled from the chosen query).
    """

    def __init__(self, key_net: StreamNet, query_net: StreamNet, n_rotations: int, crop_size: int,
                 kernel_dim: int, query_rotation: str, correlation: str, query_microbatch: int | None = None,
                 query_frame: str = "world") -> None:
        super().__init__()
        if query_rotation not in QUERY_ROTATIONS:
            raise ValueError(f"unknown query_rotation {query_rotation!r}; expected one of {QUERY_ROTATIONS}")
        if query_frame not in QUERY_FRAMES:
            raise ValueError(f"unknown query_frame {query_frame!r}; expected one of {QUERY_FRAMES}")
        if correlation not in CORRELATIONS:
            raise ValueError(f"unknown correlation {correlation!r}; expected one of {CORRELATIONS}")
        self.key_net, self.query_net = key_net, query_net
        self.n_rotations, self.crop_size, self.kernel_dim = n_rotations, crop_size, kernel_dim
        self.query_rotation, self.correlation = query_rotation, correlation
        self.query_microbatch = query_microbatch
        # the rotation index is the keypoint's yaw bin (gripper frame), not the change from the pivot's
        self.absolute = query_frame == "gripper"
        # batch statistics depend on which crops are in the batch: sharing repeats would change them
        self.share_repeats = not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in query_net.modules())
        self.register_buffer("angles", rotation_angles(n_rotations), persistent=False)

    def frame(self, yaws: torch.Tensor) -> torch.Tensor:
        """The query crop's turn for pivots of yaw bins ``yaws (N,)``: ``(N, 1)`` minus their yaws in the
        gripper frame (the held object as the fingers see it), ``(1,)`` zero in the world frame."""
        return -self.angles[yaws][:, None] if self.absolute else self.angles.new_zeros(1)

    def key(self, rgbd: torch.Tensor, clip: ClipFeatures | None, lang: torch.Tensor | None) -> torch.Tensor:
        """``(B, 4, H, W)`` -> key features ``(B, kernel_dim + head_dim, H, W)``."""
        return self.key_net(rgbd, clip, lang)

    def queries(self, rgbd: torch.Tensor, index: torch.Tensor, pivots: torch.Tensor, yaws: torch.Tensor,
                lang: torch.Tensor | None, clip_fn: Callable[[torch.Tensor], ClipFeatures | None]) -> Queries:
        """Query kernels and head context for crops of sample ``index (N,)`` at ``pivots (N, 2)`` (row, col),
        the pivot keypoints' yaw bins ``yaws (N,)`` (read in the gripper frame only).

        The query network sees only the crop and the sample's sentence, so queries repeated in
        ``(index, pivot)`` (and yaw, in the gripper frame) are computed once and shared (6-DoF demos
        revisit cells: a grasp and the lift above it are two keypoints at one cell, whose successors
        both crop there).
        """
        if not self.absolute:  # the world frame's crop does not depend on the yaw
            yaws = torch.zeros_like(index)
        if self.share_repeats:
            pairs = torch.cat([index[:, None].to(pivots.dtype), pivots, yaws[:, None].to(pivots.dtype)], dim=1)  # (N, 4)
            unique, inverse = torch.unique(pairs, dim=0, return_inverse=True)
            if len(unique) < len(pairs):
                q = self._compute_queries(rgbd, unique[:, 0].long(), unique[:, 1:3], unique[:, 3].long(), lang, clip_fn)
                return Queries(q.kernels[inverse], q.context[inverse])
        return self._compute_queries(rgbd, index, pivots, yaws, lang, clip_fn)

    def _compute_queries(self, rgbd: torch.Tensor, index: torch.Tensor, pivots: torch.Tensor, yaws: torch.Tensor,
                         lang: torch.Tensor | None, clip_fn: Callable[[torch.Tensor], ClipFeatures | None]) -> Queries:
        src = rgbd[index]
        lang = None if lang is None else lang[index]
        kd = self.kernel_dim
        frame = self.frame(yaws)
        if self.query_rotation == "input":
            crops = rotated_crops(src, pivots, self.angles + frame, self.crop_size)  # (N, R, 4, h, w)
            flat = crops.flatten(0, 1)
            flat_lang = None if lang is None else lang.repeat_interleave(self.n_rotations, dim=0)
            out = self._query_net(flat, clip_fn(flat[:, :3]), flat_lang)
            out = out.reshape(crops.shape[0], self.n_rotations, *out.shape[1:])
            return Queries(out[:, :, :kd], out[:, :, kd:].float().mean((-2, -1)))
        side = wide_crop_size(self.crop_size)
        wide = rotated_crops(src, pivots, frame, side)[:, 0]  # (N, 4, s, s), unrotated in its frame
        feats = self._query_net(wide, clip_fn(wide[:, :3]), lang).float()
        centre = torch.full((feats.shape[0], 2), float(side // 2), device=feats.device)
        # Only the correlated channels need every rotation; the head context is pooled over the
        # unrotated crop (it differs from a rotated crop's pool only in the corners).
        lo = side // 2 - self.crop_size // 2
        context = feats[:, kd:, lo:lo + self.crop_size, lo:lo + self.crop_size].mean((-2, -1))
        return Queries(rotated_crops(feats[:, :kd], centre, self.angles, self.crop_size),
                       context[:, None].expand(-1, self.n_rotations, -1))

    def _query_net(self, rgbd: torch.Tensor, clip: ClipFeatures | None, lang: torch.Tensor | None) -> torch.Tensor:
        """The query network on ``(M, 4, h, w)`` crops, in micro-batches of ``query_microbatch``
        crops under activation checkpointing when gradients flow: exact, one more forward per step,
        and only one micro-batch's activations alive at a time in backward."""
        mb = self.query_microbatch
        if not mb or not torch.is_grad_enabled() or rgbd.shape[0] <= mb:
            return self.query_net(rgbd, clip, lang)
        outs = []
        for i in range(0, rgbd.shape[0], mb):
            part = slice(i, i + mb)
            c = None if clip is None else (clip[0][part], [s[part] for s in clip[1]])
            # the micro-batch's recomputed tensors are its own business: no outer saved-tensor hooks
            outs.append(torch.utils.checkpoint.checkpoint(self.query_net, rgbd[part], c, None if lang is None else lang[part],
                                                          use_reentrant=False, respect_saved_tensors_hooks=False))
        return torch.cat(outs)

    def forward(self, key: torch.Tensor, queries: Queries, index: torch.Tensor,
                film: torch.Tensor | None = None) -> torch.Tensor:
        """Correlate the first ``kernel_dim`` channels -> logits ``(N, R, H, W)``.

        ``film (N, 2 * kernel_dim)``: per-step scale and shift of the query channels (the step
        context of the keypoint decoder; zero-initialised, so a fresh model is plain CLIPort).
        """
        kd = self.kernel_dim
        q = queries.kernels.float()
        if film is not None:
            gamma, beta = film[:, None, :kd, None, None], film[:, None, kd:, None, None]
            q = q * (1 + gamma) + beta
        # Scaled like dot-product attention: a sum of kernel_dim * crop^2 products would otherwise
        # start with logits of std ~sqrt(kernel_dim) * crop and a needle-sharp softmax (CLIPort has no
        # scale; it is a constant factor the networks can absorb).
        return correlate(key[:, :kd], q, index, self.correlation) * (kd * self.crop_size**2) ** -0.5
