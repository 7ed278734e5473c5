"""What machine a measurement came from: CPU model, architecture, cores, onnxruntime version.

Latency figures mean little without it, so `siwnet profile` and the benchmarks record it
next to their numbers.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo (Linux), else what the platform module says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            # x86 calls it "model name"; many ARM kernels only give "Hardware" or "Model".
            key, _, value = line.partition(":")
            if key.strip() in ("model name", "Hardware", "Model") and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def describe() -> dict[str, str | int]:
    """CPU, architecture, core counts and the onnxruntime version, for a report."""
    import onnxruntime  # deferred: synth and the benchmarks' parents use this module without a session

    return {
        "cpu": cpu_model(),
        "architecture": platform.machine(),
        "cores": os.cpu_count() or 1,
        "usable_cores": usable_cores(),
        "onnxruntime": onnxruntime.__version__,
    }
