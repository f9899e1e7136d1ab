"""The one-line machine description every benchmark prints beside its numbers."""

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
