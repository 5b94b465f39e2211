"""What a benchmark ran on: CPU model, its vector extensions, torch's CPU kernels and the load.

Rates measured on different machines are not comparable: this project's sessions have run on an
Intel CPU with AVX-512 and AMX, on an AMD EPYC with neither (there every rate, POGEMA's too,
was about 40% lower, and bf16 matrix products ran 20x slower than fp32 ones) and on an AMD EPYC
with AVX-512 and ``avx512_bf16`` (bf16 products 2-6x faster than fp32 ones; our env 1.6-1.8x
faster than on the AVX2 one, POGEMA 1.2x). Every benchmark prints :func:`describe_machine`
above its tables, so that a number always comes with its machine.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

#: The CPU flags that decide the speed of this project's arithmetic, in the order printed.
VECTOR_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16")


def cpu_info(path: Path = Path("/proc/cpuinfo")) -> tuple[str, set[str]]:
    """``(model name, flags)`` of the first CPU listed in ``path`` (Linux); where there is no
    such file, ``platform``'s processor name and no flags."""
    model, flags = "", set()
    if path.exists():
        fields = dict(line.split(":", 1) for line in path.read_text().split("\n\n")[0].splitlines() if ":" in line)
        fields = {key.strip(): value.strip() for key, value in fields.items()}
        model, flags = fields.get("model name", ""), set(fields.get("flags", "").split())
    return model or platform.processor() or "unknown CPU", flags


def describe_machine() -> str:
    """One line: CPU model and cores, which of :data:`VECTOR_FLAGS` it has, the kernels torch
    picked, and the 1-minute load average (other processes slow every rate)."""
    import torch

    model, flags = cpu_info()
    vector = [flag for flag in VECTOR_FLAGS if flag in flags]
    return (
        f"machine: {model}, {os.cpu_count()} cores; vector extensions: {', '.join(vector) or 'none of ' + '/'.join(VECTOR_FLAGS)}; "
        f"torch {torch.__version__} CPU kernels: {torch.backends.cpu.get_cpu_capability()}; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
