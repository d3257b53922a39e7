"""cliport6d.cpu: the entry points' thread count and allocator settings."""

from __future__ import annotations

import platform

import pytest
import torch

from cliport6d import cpu


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="the allocator settings are glibc's")
def test_glibc_accepts_the_allocator_settings():
    assert cpu.keep_freed_memory()


def test_configure_sets_torch_threads_and_leaves_them_when_none():
    before = torch.get_num_threads()
    try:
        cpu.configure(1)
        assert torch.get_num_threads() == 1
        cpu.configure(None)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
