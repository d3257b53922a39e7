"""InBackwardAdamW is AdamW's update, applied during backward, with no gradients left behind."""

import copy

import pytest
import torch
from omegaconf import OmegaConf

from cliport6d.optim import InBackwardAdamW
from cliport6d.train import make_optimizer


def _net() -> torch.nn.Module:
    torch.manual_seed(0)
    # a parameter used twice in one graph: its hook must fire once, on the summed gradient
    shared = torch.nn.Conv2d(4, 4, 3, padding=1)
    return torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3, padding=1), torch.nn.ReLU(), shared, torch.nn.ReLU(), shared)


def _train(net, opt, sched, steps, seed):
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        x = torch.randn(2, 3, 8, 8, generator=g)
        opt.zero_grad(set_to_none=True)
        net(x).square().mean().backward()
        opt.step()
        sched.step()


def _sched(opt):
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda s: 1.0 / (1 + s))


def test_in_backward_adamw_equals_fused_adamw_bitwise_and_frees_gradients():
    ref, net = _net(), _net()
    a = torch.optim.AdamW(ref.parameters(), lr=1e-2, weight_decay=0.1, fused=True)
    b = InBackwardAdamW(net.parameters(), lr=1e-2, weight_decay=0.1)
    _train(ref, a, _sched(a), 4, seed=1)
    _train(net, b, _sched(b), 4, seed=1)
    assert all(torch.equal(p, q) for p, q in zip(ref.parameters(), net.parameters()))
    assert all(p.grad is None for p in net.parameters())
    sa, sb = a.state_dict(), b.state_dict()
    assert sa["param_groups"] == sb["param_groups"]
    assert all(torch.equal(sa["state"][k][n], sb["state"][k][n]) for k in sa["state"] for n in ("step", "exp_avg", "exp_avg_sq"))


def test_in_backward_adamw_resumes_from_an_adamw_checkpoint():
    """The state dicts are AdamW's: 2 AdamW steps, then 3 in backward == 5 AdamW steps."""
    ref, net = _net(), _net()
    a = torch.optim.AdamW(ref.parameters(), lr=1e-2, fused=True)
    sa = _sched(a)
    _train(ref, a, sa, 2, seed=2)
    net.load_state_dict(ref.state_dict())
    b = InBackwardAdamW(net.parameters(), lr=1e-2)
    sb = _sched(b)  # the order train() resumes in
    b.load_state_dict(copy.deepcopy(a.state_dict()))
    sb.load_state_dict(sa.state_dict())
    _train(ref, a, sa, 3, seed=3)
    _train(net, b, sb, 3, seed=3)
    assert all(torch.equal(p, q) for p, q in zip(ref.parameters(), net.parameters()))


def _cfg(step_in_backward, grad_clip=None):
    return OmegaConf.create({"optim": {"lr": 1e-3, "weight_decay": 0.0, "grad_clip": grad_clip,
                                       "step_in_backward": step_in_backward}})


def test_make_optimizer_chooses_and_refuses_clearly():
    params = lambda: list(torch.nn.Linear(2, 2).parameters())  # noqa: E731
    assert type(make_optimizer(params(), _cfg("auto"), world=1)) is InBackwardAdamW
    assert type(make_optimizer(params(), _cfg("auto", grad_clip=1.0), world=1)) is torch.optim.AdamW
    assert type(make_optimizer(params(), _cfg("auto"), world=2)) is torch.optim.AdamW
    assert type(make_optimizer(params(), _cfg(False), world=1)) is torch.optim.AdamW
    with pytest.raises(ValueError, match="optim.grad_clip is set.*step_in_backward=auto or false"):
        make_optimizer(params(), _cfg(True, grad_clip=1.0), world=1)
    with pytest.raises(ValueError, match="must be auto, true or false"):
        make_optimizer(params(), _cfg("sometimes"), world=1)


def test_a_discarded_in_backward_adamw_is_freed_and_stops_stepping():
    import gc
    import weakref

    net = _net()
    opt = InBackwardAdamW(net.parameters(), lr=1e-2)
    gone = weakref.ref(opt)
    del opt
    gc.collect()
    assert gone() is None  # the parameters' hooks do not keep it (and its moments) alive
    plain = torch.optim.AdamW(net.parameters(), lr=1e-2)
    before = [p.detach().clone() for p in net.parameters()]
    net(torch.randn(2, 3, 8, 8)).square().mean().backward()
    assert all(p.grad is not None for p in net.parameters())  # no stale hook stepped and freed them
    plain.step()
    assert all(not torch.equal(b, p) for b, p in zip(before, net.parameters()))


def test_a_second_backward_before_step_is_an_error_not_a_second_update():
    net = _net()
    opt = InBackwardAdamW(net.parameters(), lr=1e-2)
    x = torch.randn(2, 3, 8, 8)
    opt.zero_grad()
    net(x).square().mean().backward()
    with pytest.raises(RuntimeError, match="second gradient before step"):
        net(x).square().mean().backward()
    opt.step()
    net(x).square().mean().backward()  # a new step: fine
    assert all(opt.state[p]["step"] == 2 for p in net.parameters())
