"""InBackwardAdamW is AdamW's update, applied during backward, with no gradients left behind;
InBackwardAdamW8bit is that update on 8-bit block-wise moments (an approximation, bounded here)."""

import copy

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from cliport6d.optim import (BLOCK, MIN_INT8_NUMEL, InBackwardAdamW, InBackwardAdamW8bit, dequantize_signed,
                             dequantize_unsigned, quantize_signed, quantize_unsigned)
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


def _cfg(step_in_backward, grad_clip=None, moments="fp32"):
    return OmegaConf.create({"optim": {"lr": 1e-3, "weight_decay": 0.0, "grad_clip": grad_clip,
                                       "step_in_backward": step_in_backward, "moments": moments}})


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
    assert type(make_optimizer(params(), _cfg("auto", moments="int8"), world=1)) is InBackwardAdamW8bit
    with pytest.raises(ValueError, match="int8 is implemented in the in-backward optimiser only, but optim.grad_clip"):
        make_optimizer(params(), _cfg("auto", grad_clip=1.0, moments="int8"), world=1)
    with pytest.raises(ValueError, match="int8 is implemented in the in-backward optimiser only"):
        make_optimizer(params(), _cfg(False, moments="int8"), world=1)
    with pytest.raises(ValueError, match="optim.moments must be one of"):
        make_optimizer(params(), _cfg("auto", moments="int4"), world=1)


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


def test_8bit_codes_bound_the_relative_error_and_keep_each_block_maximum():
    g = torch.Generator().manual_seed(0)
    # blocks of very different magnitudes: each has its own scale
    x = torch.randn(64, BLOCK, generator=g) * torch.logspace(-6, 2, 64)[:, None]
    x[3] = 0.0
    m = dequantize_signed(*quantize_signed(x))
    v = dequantize_unsigned(*quantize_unsigned(x.square()))
    top = x.abs().amax(1, keepdim=True)
    assert torch.equal(m[3], x[3]) and torch.equal(v[3], x[3])  # an all-zero block stays zero
    assert torch.allclose(m.abs().amax(1), top[:, 0], rtol=1e-6)  # the block maximum is exact
    assert torch.equal(torch.sign(m[m != 0]), torch.sign(x[m != 0]))
    nz = x != 0  # companded codes: <= 1 / code of relative error down to 1% of the block maximum
    assert ((m - x).abs() / x.abs())[nz & (x.abs() >= 0.01 * top)].max() < 0.08
    assert ((v - x.square()).abs() / x.square())[nz & (x.square() >= 1e-4 * top.square())].max() < 0.08


def _int8_net() -> torch.nn.Module:
    torch.manual_seed(0)
    # a channels_last conv weight of 144 blocks (viewed in memory order), a Linear whose 4288
    # weights are no multiple of BLOCK (the padded path), small tensors (fp32 moments)
    return torch.nn.Sequential(torch.nn.Conv2d(3, 64, 3, padding=1), torch.nn.ReLU(), torch.nn.Conv2d(64, 64, 3, padding=1),
                               torch.nn.ReLU(), torch.nn.Flatten(2), torch.nn.Linear(64, 67)).to(memory_format=torch.channels_last)


def _int8_data():
    g = torch.Generator().manual_seed(4)
    x = torch.randn(16, 3, 8, 8, generator=g)
    teacher = _int8_net()
    for p in teacher.parameters():  # a reachable target: another net of the same shape
        p.data.add_(torch.randn(p.shape, generator=g) * p.detach().std())
    with torch.no_grad():
        return x, teacher(x)


def _fit(net, opt, steps):
    x, y = _int8_data()
    losses = []
    for _ in range(steps):
        opt.zero_grad()
        loss = (net(x) - y).square().mean()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def test_8bit_adamw_first_step_is_adamws_and_later_steps_track_it():
    ref, net = _int8_net(), _int8_net()
    a = InBackwardAdamW(ref.parameters(), lr=1e-3, weight_decay=0.01)
    b = InBackwardAdamW8bit(net.parameters(), lr=1e-3, weight_decay=0.01)
    _fit(ref, a, 1), _fit(net, b, 1)
    # step 1 decodes all-zero moments, so only float arithmetic differs from AdamW
    assert all(torch.allclose(p, q, rtol=0, atol=1e-6) for p, q in zip(ref.parameters(), net.parameters()))
    big = [p for p in net.parameters() if p.numel() >= MIN_INT8_NUMEL]
    assert len(big) == 2 and all(b.state[p]["exp_avg_q"].dtype == torch.int8 for p in big)
    assert all("exp_avg" in b.state[p] for p in net.parameters() if p.numel() < MIN_INT8_NUMEL)
    la, lb = _fit(ref, a, 60), _fit(net, b, 60)
    assert lb[-1] < 0.6 * lb[0]  # it learns
    assert abs(lb[-1] - la[-1]) < 0.02 * la[-1]  # and follows AdamW within 2% of the loss
    with torch.no_grad():
        drift = max(float((p - q).norm() / (p - r).norm()) for p, q, r in zip(ref.parameters(), net.parameters(), _int8_net().parameters()))
    assert drift < 0.05  # the weights' distance from AdamW's, relative to how far AdamW moved them
    size = lambda opt, net: sum(t.numel() * t.element_size() for p in net.parameters()  # noqa: E731
                                if p.numel() >= MIN_INT8_NUMEL for t in opt.state[p].values())
    assert size(b, net) < 0.27 * size(a, ref)


def test_8bit_adamw_resumes_exactly_and_converts_states_both_ways():
    ref, net = _int8_net(), _int8_net()
    a = InBackwardAdamW8bit(ref.parameters(), lr=1e-3)
    _fit(ref, a, 5)
    net.load_state_dict(ref.state_dict())
    a_state = copy.deepcopy(a.state_dict())
    b = InBackwardAdamW8bit(net.parameters(), lr=1e-3)
    b.load_state_dict(a_state)
    assert all(b.state[p]["exp_avg_sq_q"].dtype == torch.uint8 for p in net.parameters() if p.numel() >= MIN_INT8_NUMEL)
    _fit(ref, a, 3), _fit(net, b, 3)
    assert all(torch.equal(p, q) for p, q in zip(ref.parameters(), net.parameters()))
    # 8-bit -> fp32 decodes the moments; fp32 -> 8-bit encodes them: both continue where they were
    b.remove_hooks()
    fp32 = InBackwardAdamW(net.parameters(), lr=1e-3)
    fp32.load_state_dict(copy.deepcopy(b.state_dict()))
    st = fp32.state[net[2].weight]
    assert set(st) == {"step", "exp_avg", "exp_avg_sq"} and st["exp_avg"].stride() == net[2].weight.stride()
    m = dequantize_signed(b.state[net[2].weight]["exp_avg_q"], b.state[net[2].weight]["exp_avg_scale"])
    assert torch.equal(st["exp_avg"].permute(0, 2, 3, 1).reshape(-1), m.reshape(-1))  # channels_last memory order
    fp32.remove_hooks()
    back = InBackwardAdamW8bit(net.parameters(), lr=1e-3)
    back.load_state_dict(copy.deepcopy(fp32.state_dict()))
    for p in net.parameters():
        if p.numel() >= MIN_INT8_NUMEL:
            assert torch.equal(back.state[p]["exp_avg_q"], b.state[p]["exp_avg_q"])  # codes survive the round trip
    losses = _fit(net, back, 3)
    assert all(np.isfinite(losses))


def test_8bit_update_runs_eagerly_under_a_dispatch_mode_and_matches_the_compiled_one():
    """torch.compile refuses dispatch modes (the benchmark's FLOP counter): the same update runs eagerly."""
    from torch.utils.flop_counter import FlopCounterMode

    compiled, eager = _int8_net(), _int8_net()
    a = InBackwardAdamW8bit(compiled.parameters(), lr=1e-3)
    b = InBackwardAdamW8bit(eager.parameters(), lr=1e-3)
    _fit(compiled, a, 3)
    with FlopCounterMode(display=False):
        _fit(eager, b, 3)
    # A moment code on a rounding boundary may round the other way (below): that step's update then
    # differs by about one code step of the 127 per side (lr / 127), so 3 steps stay within 3 lr / 127.
    assert all(torch.allclose(p, q, rtol=0, atol=3 * 1e-3 / 127) for p, q in zip(compiled.parameters(), eager.parameters()))
    for p, q in zip(compiled.parameters(), eager.parameters()):
        if p.numel() >= MIN_INT8_NUMEL:  # codes agree but for values on a rounding boundary
            assert (a.state[p]["exp_avg_q"] != b.state[q]["exp_avg_q"]).float().mean() < 1e-3
