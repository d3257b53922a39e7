"""cliport6d.cpu: the entry points' thread count and allocator settings."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest
import torch

from cliport6d import cpu


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="the allocator settings are glibc's")
def test_glibc_accepts_the_allocator_settings():
    assert cpu.keep_freed_memory()
    assert cpu.configure(None, flush_denormal=False)  # configure reports them in force
    assert not cpu.configure(None, flush_denormal=False, keep_memory=False)


def test_configure_sets_torch_threads_and_leaves_them_when_none():
    before = torch.get_num_threads()
    try:
        cpu.configure(1)
        assert torch.get_num_threads() == 1
        cpu.configure(None)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
        torch.set_flush_denormal(False)  # configure set it on this thread; the other tests run as before


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="torch's flush-to-zero switch is x86's")
def test_configure_flushes_subnormals_in_every_torch_thread():
    """Subnormal inputs (the smallest, made from integer bits so no float conversion on the main
    thread flushes them first) multiply to 0 on both OpenMP threads of a fresh process once
    configure ran first; without it they stay subnormal (so the check can fail)."""
    code = """
import sys, torch
from cliport6d import cpu
cpu.configure(2, flush_denormal=sys.argv[1] == "1")
x = torch.ones(1 << 22, dtype=torch.int32).view(torch.float32)
print(float((x * 1.0 != 0).float().mean()))
"""
    out = {flag: float(subprocess.run([sys.executable, "-c", code, flag], capture_output=True, text=True, check=True).stdout)
           for flag in ("0", "1")}
    assert out == {"0": 1.0, "1": 0.0}
