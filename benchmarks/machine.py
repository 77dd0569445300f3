"""Describe the machine a benchmark ran on."""

import os
import platform


def describe() -> str:
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import casadi
    import numpy

    return (f"{platform.node()} | {platform.system()} {platform.machine()} | {cpu} | {os.cpu_count()} cores | "
            f"Python {platform.python_version()} | casadi {casadi.__version__} | numpy {numpy.__version__}")
