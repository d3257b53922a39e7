"""Optimisers for :mod:`cliport6d.train`.

At CLIPort's full size the trainable weights are 277 M parameters: in fp32 their gradients alone
are 1.1 GB, held from the end of backward until the optimiser step, and AdamW's two moments are
2.2 GB more for the whole run.

* :class:`InBackwardAdamW` steps each parameter inside backward as soon as its gradient is
  complete and frees that gradient then, so at most one parameter's gradient is alive at a time.
  The update is AdamW's own, with AdamW's state and state dict: it is exact, and checkpoints move
  freely between the two.
* :class:`InBackwardAdamW8bit` is that optimiser with both moments stored in 8 bits per element
  in blocks of :data:`BLOCK` with one fp32 scale each (block-wise quantisation, Dettmers et al.
  2022, "8-bit Optimizers via Block-wise Quantization"): 2.2 GB of moments become 0.56 GB. It is
  an APPROXIMATION of AdamW (the moments carry ~1% rounding error), so it is a config choice
  (``optim.moments: int8``) whose learning cost is measured in docs/experiments.md.
"""

from __future__ import annotations

import functools
import math
import weakref
from typing import Iterable

import torch
from torch.utils._python_dispatch import _get_current_dispatch_mode

BLOCK = 256  # elements per quantisation block (one fp32 scale each: 1.6% of the 8-bit state)
# Tensors smaller than this keep fp32 moments (biases, norms, heads: 0.1 M of the 277 M
# parameters), as in bitsandbytes: their memory is nothing and they are the most sensitive.
MIN_INT8_NUMEL = 4096
_SIGNED, _UNSIGNED = 127.0, 255.0
_TINY = 1e-30  # an all-zero block keeps a zero scale and quantises to zeros


# Companded codes rather than linear ones: a block's small entries would otherwise all round to
# zero. The first moment is stored as sqrt(|m| / max|m|) (signed), the second as (v / max v)^(1/4),
# i.e. sqrt of the sqrt(v) that divides the update; both decode with multiplications only, and
# rounding to nearest keeps runs reproducible.
def quantize_signed(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(nb, BLOCK)`` float -> (codes ``(nb, BLOCK)`` int8, block scales ``(nb, 1)`` fp32)."""
    scale = x.abs().amax(1, keepdim=True)
    t = x / scale.clamp_min(_TINY)
    return (t.abs().sqrt() * _SIGNED).round().copysign(t).to(torch.int8), scale


def dequantize_signed(q: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    x = q.float()
    return x * x.abs() * (scale / _SIGNED**2)


def quantize_unsigned(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(nb, BLOCK)`` float >= 0 -> (codes ``(nb, BLOCK)`` uint8, block scales ``(nb, 1)`` fp32)."""
    scale = x.amax(1, keepdim=True)
    return ((x / scale.clamp_min(_TINY)).sqrt().sqrt() * _UNSIGNED).round().to(torch.uint8), scale


def dequantize_unsigned(q: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    x = q.float().square()
    return x.square() * (scale / _UNSIGNED**4)


def _adamw_int8_(p: torch.Tensor, g: torch.Tensor, mq: torch.Tensor, ms: torch.Tensor, vq: torch.Tensor,
                 vs: torch.Tensor, lr: float, weight_decay: float, beta1: float, beta2: float, eps: float,
                 bias1: float, bias2: float) -> None:
    """One AdamW step in place on ``(nb, BLOCK)`` blocks: ``p``, ``g`` fp32, moments as codes ``mq``
    int8 / ``vq`` uint8 with scales ``ms`` / ``vs (nb, 1)``. torch.optim.AdamW's arithmetic on the
    decoded moments; the new moments are re-encoded with fresh block scales."""
    m = dequantize_signed(mq, ms).lerp(g, 1 - beta1)
    v = dequantize_unsigned(vq, vs) * beta2 + (1 - beta2) * g * g
    p.copy_(p * (1 - lr * weight_decay) - (lr / bias1) * m / (v.sqrt() / math.sqrt(bias2) + eps))
    q, scale = quantize_signed(m)
    mq.copy_(q)
    ms.copy_(scale)
    q, scale = quantize_unsigned(v)
    vq.copy_(q)
    vs.copy_(scale)


@functools.cache
def _int8_kernel():
    # One fused pass (inductor's C++): eager, the ~30 elementwise ops cost ~2 s per step at full
    # size on 2 cores against ~0.2 s for fp32 AdamW's fused kernel.
    return torch.compile(_adamw_int8_, dynamic=True, fullgraph=True)


def _memory_order(t: torch.Tensor) -> torch.Tensor | None:
    """A 1-D view of ``t`` in memory order (contiguous or channels_last), or None."""
    dense = t.is_contiguous() or (t.dim() == 4 and t.is_contiguous(memory_format=torch.channels_last))
    return t.as_strided((t.numel(),), (1,)) if dense else None


class InBackwardAdamW(torch.optim.AdamW):
    """``torch.optim.AdamW(fused=True)`` whose step runs per parameter during ``backward()``.

    Usage is AdamW's: ``zero_grad(); loss.backward(); step()``, except that the parameters are
    already updated when ``backward()`` returns (``step()`` only closes the step) and their
    ``.grad`` is ``None``. So it cannot be combined with anything that needs every gradient at once
    (gradient clipping by global norm, accumulation over several backward passes, DDP's all-reduce);
    a parameter reached by a second backward before ``step()`` is an error rather than a second
    update. Parameters must live on one device (the hooks share the optimiser's groups).
    """

    def __init__(self, params: Iterable[torch.nn.Parameter], lr: float, weight_decay: float = 0.0) -> None:
        super().__init__(params, lr=lr, weight_decay=weight_decay, fused=True)
        # by index: load_state_dict replaces the group dicts, not their order
        self._group = {p: i for i, g in enumerate(self.param_groups) for p in g["params"]}
        self._stepped: set[torch.nn.Parameter] = set()
        # The hooks live on the parameters: through a weak reference, so a discarded optimiser is
        # freed (with its moments) and its hooks removed instead of stepping the parameters forever.
        ref = weakref.ref(self)

        def hook(p: torch.nn.Parameter) -> None:
            opt = ref()
            if opt is not None:
                opt._step_one(p)

        self._hooks = [p.register_post_accumulate_grad_hook(hook) for p in self._group]
        weakref.finalize(self, _remove_all, self._hooks)

    def add_param_group(self, param_group: dict) -> None:
        if hasattr(self, "_hooks"):  # after __init__: the new parameters would have no hook
            raise NotImplementedError("InBackwardAdamW takes its parameter groups at construction only")
        super().add_param_group(param_group)

    def load_state_dict(self, state_dict: dict) -> None:
        # 8-bit codes bypass AdamW's loader, which would cast them to the parameter's dtype (a
        # transient fp32 copy four times their size)
        codes = {i: {k: st[k] for k in _INT8_KEYS if k in st} for i, st in state_dict["state"].items()}
        plain = {i: {k: v for k, v in st.items() if k not in _INT8_KEYS} for i, st in state_dict["state"].items()}
        torch.optim.AdamW.load_state_dict(self, {**state_dict, "state": plain})
        for group in self.param_groups:  # an older checkpoint's groups may say fused=None
            group["fused"], group["foreach"] = True, None
        saved = [i for g in state_dict["param_groups"] for i in g["params"]]
        params = [p for g in self.param_groups for p in g["params"]]
        for i, p in zip(saved, params):
            if codes.get(i):
                self._adopt_codes(p, {k: v.to(p.device) for k, v in codes[i].items()})
            elif "exp_avg" in self.state.get(p, {}):
                self._adopt_fp32(p)

    def _adopt_codes(self, p: torch.nn.Parameter, codes: dict) -> None:
        """A run that used 8-bit moments continues in fp32: decode them."""
        self.state[p]["exp_avg"], self.state[p]["exp_avg_sq"] = _decode(p, codes)

    def _adopt_fp32(self, p: torch.nn.Parameter) -> None:
        pass

    def _step_one(self, p: torch.nn.Parameter) -> None:
        if p in self._stepped:
            raise RuntimeError("InBackwardAdamW: a parameter got a second gradient before step(); it updates "
                               "inside each backward, so one backward per step (optim.step_in_backward=false "
                               "accumulates several)")
        if p.grad is None:
            raise RuntimeError("InBackwardAdamW: a parameter's gradient was gone when its hook ran: another "
                               "in-backward optimiser holds it too (call remove_hooks() on the one to retire)")
        self._stepped.add(p)
        self._update(p)
        p.grad = None

    def _update(self, p: torch.nn.Parameter) -> None:
        # AdamW.step over a one-parameter view of p's group: the group's live hyperparameters (the
        # scheduler's lr) and the optimiser's own state initialisation and kernel, for p alone.
        groups = self.param_groups
        self.param_groups = [{**groups[self._group[p]], "params": [p]}]
        try:
            torch.optim.AdamW.step(self)
        finally:
            self.param_groups = groups

    @torch.no_grad()
    def step(self, closure=None) -> None:
        """Close the step: every parameter with a gradient was updated during backward."""
        if closure is not None:
            raise ValueError("InBackwardAdamW steps inside backward; a closure cannot re-run it")
        self._stepped.clear()

    def zero_grad(self, set_to_none: bool = True) -> None:
        self._stepped.clear()
        super().zero_grad(set_to_none)

    def remove_hooks(self) -> None:
        """Detach from the parameters (a later backward no longer steps them)."""
        _remove_all(self._hooks)


def _remove_all(handles: list) -> None:
    for h in handles:
        h.remove()
    handles.clear()


_INT8_KEYS = ("exp_avg_q", "exp_avg_scale", "exp_avg_sq_q", "exp_avg_sq_scale")


def _viewable(t: torch.Tensor) -> bool:
    return t.numel() % BLOCK == 0 and _memory_order(t) is not None


def _blocks(t: torch.Tensor) -> torch.Tensor:
    """``t`` as ``(nb, BLOCK)`` blocks: a view in memory order where :func:`_viewable`, else a
    zero-padded copy in logical order (whose result the caller writes back)."""
    if _viewable(t):
        return _memory_order(t).view(-1, BLOCK)
    out = t.new_zeros(math.ceil(t.numel() / BLOCK) * BLOCK)
    out[:t.numel()] = t.reshape(-1)
    return out.view(-1, BLOCK)


def _unblock(blocks: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """The inverse of :func:`_blocks`: a tensor shaped and laid out like ``like``."""
    out = torch.empty_like(like)
    if _viewable(like):
        _memory_order(out).copy_(blocks.reshape(-1))
    else:
        out.copy_(blocks.reshape(-1)[:like.numel()].view(like.shape))
    return out


def _decode(p: torch.Tensor, st: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """fp32 ``(exp_avg, exp_avg_sq)`` shaped like ``p`` from its 8-bit state."""
    return (_unblock(dequantize_signed(st["exp_avg_q"], st["exp_avg_scale"]), p),
            _unblock(dequantize_unsigned(st["exp_avg_sq_q"], st["exp_avg_sq_scale"]), p))


class InBackwardAdamW8bit(InBackwardAdamW):
    """:class:`InBackwardAdamW` with 8-bit block-wise moments (APPROXIMATION; see module docstring).

    Tensors of at least :data:`MIN_INT8_NUMEL` elements keep ``exp_avg_q`` int8 / ``exp_avg_sq_q``
    uint8 codes ``(nb, BLOCK)`` in the parameter's memory order with ``*_scale (nb, 1)`` fp32; the
    others keep AdamW's fp32 state and update. ``load_state_dict`` accepts AdamW's fp32 state (it
    is quantised), and :class:`InBackwardAdamW` accepts this one's (it is decoded), so a run can
    switch either way on resume. The first step compiles the fused update (~10 s, then cached).
    """

    def _update(self, p: torch.nn.Parameter) -> None:
        if p.numel() < MIN_INT8_NUMEL:
            return super()._update(p)
        group = self.param_groups[self._group[p]]
        st = self.state[p]
        if not st:
            nb = math.ceil(p.numel() / BLOCK)
            st["step"] = torch.tensor(0.0)
            st["exp_avg_q"] = torch.zeros(nb, BLOCK, dtype=torch.int8, device=p.device)
            st["exp_avg_scale"] = torch.zeros(nb, 1, device=p.device)
            st["exp_avg_sq_q"] = torch.zeros(nb, BLOCK, dtype=torch.uint8, device=p.device)
            st["exp_avg_sq_scale"] = torch.zeros(nb, 1, device=p.device)
        st["step"] += 1
        k = float(st["step"])
        beta1, beta2 = group["betas"]
        lr = float(group["lr"])
        with torch.no_grad():
            pb = _blocks(p.detach())
            grad = p.grad if p.grad.stride() == p.stride() else torch.empty_like(p).copy_(p.grad)
            args = (pb, _blocks(grad), st["exp_avg_q"], st["exp_avg_scale"], st["exp_avg_sq_q"], st["exp_avg_sq_scale"],
                    lr, float(group["weight_decay"]), float(beta1), float(beta2), float(group["eps"]),
                    1 - beta1**k, 1 - beta2**k)
            if _get_current_dispatch_mode() is not None:  # FLOP counters, debug modes: torch.compile refuses them
                _adamw_int8_(*args)
            else:
                try:
                    _int8_kernel()(*args)
                except Exception as e:
                    raise RuntimeError(f"optim.moments=int8: compiling or running the fused 8-bit AdamW update failed "
                                       f"({type(e).__name__}). torch.compile's CPU backend needs a C++ compiler (g++ on "
                                       f"Debian: scripts/setup.sh installs it); optim.moments=fp32 needs none") from e
            if not _viewable(p):
                p.copy_(_unblock(pb, p))

    def _adopt_codes(self, p: torch.nn.Parameter, codes: dict) -> None:
        self.state[p].update(codes)

    def _adopt_fp32(self, p: torch.nn.Parameter) -> None:
        """An fp32 AdamW run continues in 8 bits: encode its moments."""
        if p.numel() >= MIN_INT8_NUMEL:
            st = self.state[p]
            st["exp_avg_q"], st["exp_avg_scale"] = quantize_signed(_blocks(st.pop("exp_avg")))
            st["exp_avg_sq_q"], st["exp_avg_sq_scale"] = quantize_unsigned(_blocks(st.pop("exp_avg_sq")))
