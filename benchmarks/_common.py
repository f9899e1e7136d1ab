"""What every benchmark script shares: the machine description and the best-of-N timer."""

from __future__ import annotations

import os
import platform


def describe_machine() -> str:
    """OS, architecture, CPU model (from /proc/cpuinfo), core count and Python version."""
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def seconds_per_call(fn, repeats: int = 5, min_time: float = 0.2) -> float:
    """Best of ``repeats`` timings of ``fn()``, each of enough calls to last about ``min_time`` s."""
    import time

    fn()  # compile / warm caches
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        if time.perf_counter() - t0 > min_time / 4 or n > 1 << 22:
            break
        n *= 4
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best
