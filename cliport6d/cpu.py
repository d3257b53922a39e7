"""Process settings for training and evaluation on the CPU: torch's thread count, subnormal floats
flushed to zero (:func:`configure`) and the allocator.

glibc's malloc serves blocks above its mmap threshold (at most 32 MB by default) with fresh
``mmap``s and returns freed heap tops to the kernel, so every training step's large tensors (the
transport volumes, FFT buffers, activations) come back as zero-filled pages: measured with
``benchmarks/bench_train.py``-style steps of ``transporter_lang_cpu_sixdof`` in 6-DoF mode, a third
of the process's CPU time was the kernel's, and keeping freed memory for reuse made a step 1.3x
faster (docs/benchmarks.md). The cost is that the process holds its peak memory until it exits.
"""

from __future__ import annotations

import ctypes
import ctypes.util

# mallopt(3) parameters (C ints) and the values used: blocks up to 1 GiB from the heap, up to 2 GiB
# of freed heap top kept instead of trimmed back to the kernel, 1 GiB of padding per heap growth.
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
_SETTINGS = ((_M_MMAP_THRESHOLD, 1 << 30), (_M_TRIM_THRESHOLD, 2**31 - 1), (_M_TOP_PAD, 1 << 30))


def keep_freed_memory() -> bool:
    """Set glibc malloc to reuse freed memory (module docstring); False where the C library is not
    glibc (the settings are an optimisation, nothing depends on them)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return all(mallopt(param, value) == 1 for param, value in _SETTINGS)


def configure(threads: int | None, flush_denormal: bool = True, keep_memory: bool = True) -> bool:
    """For an entry point on the CPU: subnormal floats flushed to zero (``flush_denormal``),
    ``threads`` torch threads (None: torch's default) and, with ``keep_memory``, the allocator
    settings of :func:`keep_freed_memory`. Returns whether those allocator settings are in force.

    Why flush: x86 CPUs compute with subnormal floats (|x| < 1.2e-38) through a slow microcode
    path, and training makes them: AdamW's first moment of a weight whose gradient stays zero
    decays by 0.9 a step into that range (5% of a CPU model's values after 1000 steps), and a
    sharpened softmax can underflow into it. Without flushing, a long run's steps grew slower and
    slower; a trained checkpoint's step was 1.55x faster with it (benchmarks/bench_denormal.py,
    docs/benchmarks.md). The mode is a per-thread CPU flag that
    threads inherit when they are created, so it must be set before torch's first parallel
    operation starts its OpenMP workers: call this first thing in the process.
    """
    import torch  # here, so that importing this module stays cheap

    if flush_denormal:
        torch.set_flush_denormal(True)
    if threads is not None:
        torch.set_num_threads(int(threads))
    return keep_memory and keep_freed_memory()
