"""Optimisers for :mod:`cliport6d.train`.

At CLIPort's full size the trainable weights are 277 M parameters: in fp32 their gradients alone
are 1.1 GB, held from the end of backward until the optimiser step. :class:`InBackwardAdamW`
steps each parameter inside backward as soon as its gradient is complete and frees that gradient
then, so at most one parameter's gradient is alive at a time. The update is AdamW's own, with
AdamW's state and state dict: it is exact, and checkpoints move freely between the two.
"""

from __future__ import annotations

import weakref
from typing import Iterable

import torch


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
        super().load_state_dict(state_dict)
        for group in self.param_groups:  # an older checkpoint's groups may say fused=None
            group["fused"], group["foreach"] = True, None

    def _step_one(self, p: torch.nn.Parameter) -> None:
        if p in self._stepped:
            raise RuntimeError("InBackwardAdamW: a parameter got a second gradient before step(); it updates "
                               "inside each backward, so one backward per step (optim.step_in_backward=false "
                               "accumulates several)")
        self._stepped.add(p)
        # AdamW.step over a one-parameter view of p's group: the group's live hyperparameters (the
        # scheduler's lr) and the optimiser's own state initialisation and kernel, for p alone.
        groups = self.param_groups
        self.param_groups = [{**groups[self._group[p]], "params": [p]}]
        try:
            super().step()
        finally:
            self.param_groups = groups
        p.grad = None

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
