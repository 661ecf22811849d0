"""The CPU this process runs on: its model, its instruction-set flags, and what it computes natively.

Benchmarks print :func:`describe` beside their numbers, since a figure measured
on one CPU says little about another; :func:`native_bf16` decides the number
format of ``bf16 = "auto"`` (:class:`fpctl.learn.settings.SACSettings`).

The facts come from ``/proc/cpuinfo`` (Linux); elsewhere the model is
``platform.processor()`` and the flags are unknown (empty).

>>> from fpctl.cpu import describe
>>> isinstance(describe(), str)
True
"""

from __future__ import annotations

import contextlib
import functools
import os
import platform
import time
from collections.abc import Iterator
from pathlib import Path

__all__ = ["CLOCKS", "ISA_FLAGS", "cpu_flags", "cpu_model", "describe", "native_bf16", "slow_clocks"]

#: The flags that decide how fast the arithmetic of this project runs, in the order :func:`describe` lists them.
ISA_FLAGS = ("avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "avx512_bf16", "avx512_fp16",
             "amx_tile", "amx_bf16", "amx_int8", "neon", "asimd", "sve")

_CPUINFO = Path("/proc/cpuinfo")


@functools.lru_cache(maxsize=1)
def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of ``/proc/cpuinfo`` (empty where there is none)."""
    try:
        text = _CPUINFO.read_text(errors="replace")
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break
            continue
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_model() -> str:
    """The CPU's model name, e.g. ``'Intel(R) Xeon(R) Processor'``; ``'unknown CPU'`` if nothing says."""
    info = _cpuinfo()
    name = info.get("model name") or info.get("Model") or info.get("Hardware") or platform.processor()
    return name or "unknown CPU"


@functools.lru_cache(maxsize=1)
def cpu_flags() -> frozenset[str]:
    """The CPU's instruction-set flags (``flags`` on x86, ``Features`` on Arm); empty where unknown."""
    info = _cpuinfo()
    return frozenset((info.get("flags") or info.get("Features") or "").split())


def native_bf16() -> bool:
    """Whether the CPU multiplies bfloat16 matrices in hardware faster than float32: AMX (``amx_bf16``).

    AVX512-BF16 alone is not enough: its dot products run at about float32's
    rate, and the conversions around them then make a bfloat16 step slower. Off
    x86, or with the flags unknown, the answer is False (float32).
    """
    return "amx_bf16" in cpu_flags()


def describe() -> str:
    """One line for a benchmark's header: model, cores this process may use, and the relevant ISA flags."""
    flags = cpu_flags()
    present = [f for f in ISA_FLAGS if f in flags]
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    if present:
        isa = ", ".join(present)
    else:
        isa = "no AVX2, AVX-512, AMX or Arm SIMD flags" if flags else "flags unknown"
    return f"CPU: {cpu_model()} ({platform.machine()}, {cores} cores); ISA: {isa}"


#: The clocks of Python's :mod:`time` module that :func:`slow_clocks` speeds up.
CLOCKS = ("thread_time", "process_time", "perf_counter", "monotonic", "time")


@contextlib.contextmanager
def slow_clocks(factor: float) -> Iterator[None]:
    """Within the block every clock of :data:`CLOCKS` runs ``factor`` times fast: this CPU as one that much slower.

    A controller that reads a clock (the MPC's real-time mode) then sees each
    step take ``factor`` times longer, as it would on a slower machine, while the
    arithmetic stays this machine's. Only the ``time`` module's functions are
    replaced (code that imported them by name before keeps the real ones); the
    ``_ns`` variants are left alone.

    Parameters
    ----------
    factor : float
        How much faster the clocks run (> 0; 10 simulates a machine ten times slower).

    Examples
    --------
    >>> import time
    >>> from fpctl.cpu import slow_clocks
    >>> with slow_clocks(10.0):
    ...     t0 = time.perf_counter(); time.sleep(0.01); elapsed = time.perf_counter() - t0
    >>> elapsed >= 0.1
    True
    """
    if not factor > 0:
        raise ValueError(f"factor: must be > 0, got {factor!r}")
    real = {name: getattr(time, name) for name in CLOCKS}
    for name, clock in real.items():
        t0 = clock()
        setattr(time, name, lambda clock=clock, t0=t0: t0 + factor * (clock() - t0))
    try:
        yield
    finally:
        for name, clock in real.items():
            setattr(time, name, clock)
