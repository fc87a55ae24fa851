"""What machine a run ran on: the same seed gives another trajectory on another CPU kind (float
rounding differs between BLAS paths), and ``loss.matmul_precision=auto`` picks bfloat16 only
where the CPU has AMX, so every run records its CPU."""

from __future__ import annotations

import functools
import platform
import re
from pathlib import Path

# the instruction sets that change which matmul kernels run
ISA_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16")


def first_processor(cpuinfo: str) -> dict[str, str]:
    """The first processor's fields ("model name", "flags", "vendor_id", ...) of a
    /proc/cpuinfo text: its first block, up to the first blank line; the first of a repeated
    key wins."""
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            break  # the end of the first processor's block
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    return fields


@functools.cache
def _first_cpu() -> dict[str, str]:
    """``first_processor`` of this machine's /proc/cpuinfo; empty where there is no such file."""
    cpuinfo = Path("/proc/cpuinfo")
    return first_processor(cpuinfo.read_text()) if cpuinfo.exists() else {}


@functools.cache
def cpu_info() -> dict:
    """``describe_cpu`` of this machine's first processor."""
    return describe_cpu(_first_cpu())


def describe_cpu(cpu: dict[str, str]) -> dict:
    """{"model": the CPU's name, "isa": the ``ISA_FLAGS`` it has, in that order,
    "torch_capability": the vector ISA torch's kernels dispatch to, "blas": torch's BLAS and its
    version, "torch": torch's version}, from ``first_processor``'s fields."""
    import torch

    flags = set(cpu.get("flags", "").split())
    return {
        "model": cpu.get("model name") or platform.processor() or platform.machine(),
        "isa": [f for f in ISA_FLAGS if f in flags],
        "torch_capability": torch.backends.cpu.get_cpu_capability(),
        "blas": torch_blas(),
        "torch": torch.__version__,
    }


def torch_blas() -> str:
    """torch's BLAS as its build reports it: "mkl 2024.2", "openblas", ..."""
    import torch

    config = torch.__config__.show()
    blas = re.search(r"BLAS_INFO=(\w+)", config)
    name = blas.group(1) if blas else "unknown"
    version = re.search(r"Math Kernel Library Version ([\d.]+)", config)
    return f"{name} {version.group(1)}" if name == "mkl" and version else name


def cpu_vendor() -> str:
    """/proc/cpuinfo's ``vendor_id`` ("AuthenticAMD", "GenuineIntel"), or "" where there is none."""
    return _first_cpu().get("vendor_id", "")
