"""Fusion of two feature maps, or of a feature map and a sentence embedding, chosen by name.

* ``add``, ``mult`` (CLIPort's language fusion: element-wise product), ``max``: parameter-free;
* ``concat``: concatenate, ReLU, 1x1 conv back to ``channels`` (CLIPort's transport stream fusion,
  which it calls ``conv``);
* ``film`` (language only): ``x * (1 + gamma(l)) + beta(l)``.

:class:`LanguageMatch` is the early counterpart: per-pixel features of the raw input matched
against queries read from the sentence, giving maps the spatial stream takes as extra input channels.

A sentence embedding ``(B, D)`` is first projected to ``channels`` by a learned linear layer
(CLIPort's per-decoder-layer ``lang_proj``) and broadcast over the map.
"""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from cliport6d.models.blocks import Conv2d

MAP_FUSIONS = ("add", "mult", "max", "concat")
LANGUAGE_FUSIONS = MAP_FUSIONS + ("film",)


def _combine(kind: str, x: torch.Tensor, y: torch.Tensor, conv: nn.Module | None) -> torch.Tensor:
    if kind == "add":
        return x + y
    if kind == "mult":
        return x * y
    if kind == "max":
        return torch.maximum(x, y)
    return conv(torch.cat([x, y.expand_as(x)], dim=1))


def _concat_conv(channels: int) -> nn.Module:
    return nn.Sequential(nn.ReLU(), Conv2d(2 * channels, channels, 1, bias=False))


class MapFusion(nn.Module):
    """Fuse two ``(N, C, H, W)`` maps (e.g. the spatial and semantic streams' outputs)."""

    def __init__(self, kind: str, channels: int) -> None:
        super().__init__()
        if kind not in MAP_FUSIONS:
            raise ValueError(f"unknown map fusion {kind!r}; expected one of {MAP_FUSIONS}")
        self.kind = kind
        self.conv = _concat_conv(channels) if kind == "concat" else None

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return _combine(self.kind, x, y, self.conv)


class LanguageFusion(nn.Module):
    """Fuse a map ``(N, C, H, W)`` with a sentence embedding ``(N, D)`` projected to ``C``."""

    def __init__(self, kind: str, channels: int, lang_dim: int) -> None:
        super().__init__()
        if kind not in LANGUAGE_FUSIONS:
            raise ValueError(f"unknown language fusion {kind!r}; expected one of {LANGUAGE_FUSIONS}")
        self.kind = kind
        self.proj = nn.Linear(lang_dim, 2 * channels if kind == "film" else channels)
        self.conv = _concat_conv(channels) if kind == "concat" else None

    def forward(self, x: torch.Tensor, lang: torch.Tensor) -> torch.Tensor:
        l = self.proj(lang).to(x.dtype)[:, :, None, None]
        if self.kind == "film":
            gamma, beta = l.chunk(2, dim=1)
            return x * (1 + gamma) + beta
        return _combine(self.kind, x, l, self.conv)


class LanguageMatch(nn.Module):
    """``k`` maps of how well each pixel matches what the sentence names, from the input itself.

    ``forward(x (N, C, H, W), lang (N, D)) -> (N, k, H, W)``: a two-layer 1x1 embedding ``e(x)`` of
    each pixel (``dim`` channels) dotted with ``k`` queries linear in the sentence embedding.

    Why: decoder-stage FiLM gates channels deep in the network, after the encoder has mixed each
    pixel's colour with its neighbourhood; a per-pixel match against the raw colour and height is
    one small colour/word map shared by every pixel and scene, which few demonstrations can fit.
    """

    def __init__(self, in_ch: int, lang_dim: int, k: int, dim: int = 16) -> None:
        super().__init__()
        self.k, self.dim = k, dim
        self.embed = nn.Sequential(Conv2d(in_ch, dim, 1), nn.ReLU(inplace=True), Conv2d(dim, dim, 1))
        self.query = nn.Linear(lang_dim, k * dim)

    def forward(self, x: torch.Tensor, lang: torch.Tensor) -> torch.Tensor:
        e = self.embed(x)
        q = self.query(lang).to(e.dtype).view(-1, self.k, self.dim)
        return torch.einsum("nchw,nkc->nkhw", e, q) * self.dim ** -0.5


class LanguageRoles(nn.Module):
    """``k`` learned queries over the instruction's token states, each pooling the tokens it
    attends to: ``forward(tokens (N, T, D), mask (N, T) bool) -> (N, k * D)``, each of the ``k``
    parts unit length (as the mean-pooled sentence embedding is). Padding tokens get no weight.

    Why: a mean over tokens keeps little of which word plays which part, so "pick up the red cube
    and put it in the green area" and its colour-swapped twin embed almost alike, and the maps read
    from it cannot tell the object's colour from the target's (pick-cube placed into the wrong
    area half the time, docs/experiments.md). A contextual encoder's token states do differ by
    role ("red" before "cube" vs. before "area"); a query can learn to pick out one role's word.
    """

    def __init__(self, dim: int, k: int) -> None:
        super().__init__()
        self.k, self.dim = k, dim
        self.query = nn.Parameter(torch.randn(k, dim) * dim ** -0.5)

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        scores = torch.einsum("ntd,kd->nkt", tokens, self.query) * self.dim ** -0.5
        weights = scores.masked_fill(~mask[:, None, :], float("-inf")).softmax(-1)
        return F.normalize(torch.einsum("nkt,ntd->nkd", weights, tokens), dim=-1).flatten(1)
