"""Optimisers for :mod:`cliport6d.train`.

At CLIPort's full size the trainable weights are 277 M parameters: in fp32 their gradients alone
are 1.1 GB, held from the end of backward until the optimiser step. :class:`InBackwardAdamW`
steps each parameter inside backward as soon as its gradient is complete and frees that gradient
then, so at most one parameter's gradient is alive at a time. The update is AdamW's own, with
AdamW's state and state dict: it is exact, and checkpoints move freely between the two.
"""

from __future__ import annotations

from typing import Iterable

import torch


class InBackwardAdamW(torch.optim.AdamW):
    """``torch.optim.AdamW(fused=True)`` whose step runs per parameter during ``backward()``.

    Usage is AdamW's: ``zero_grad(); loss.backward(); step()``, except that the parameters are
    already updated when ``backward()`` returns (``step()`` has nothing left to do) and their
    ``.grad`` is ``None``. So it cannot be combined with anything that needs every gradient at once
    (gradient clipping by global norm, accumulation over several backward passes, DDP's all-reduce).
    """

    def __init__(self, params: Iterable[torch.nn.Parameter], lr: float, weight_decay: float = 0.0) -> None:
        super().__init__(params, lr=lr, weight_decay=weight_decay, fused=True)
        # by index: load_state_dict replaces the group dicts, not their order
        self._group = {p: i for i, g in enumerate(self.param_groups) for p in g["params"]}
        self._hooks = [p.register_post_accumulate_grad_hook(self._step_one) for p in self._group]

    def _step_one(self, p: torch.nn.Parameter) -> None:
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
        """Nothing to do: every parameter was stepped during backward."""
        if closure is not None:
            raise ValueError("InBackwardAdamW steps inside backward; a closure cannot re-run it")

    def remove_hooks(self) -> None:
        """Detach from the parameters (a later backward no longer steps them)."""
        for h in self._hooks:
            h.remove()
        self._hooks = []
