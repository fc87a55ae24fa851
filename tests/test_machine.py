"""The machine a run records (summary.json, throughput rows): read off this machine."""

from pathlib import Path

import torch

from chapter_trl.machine import ISA_FLAGS, cpu_info


def test_cpu_info_reads_this_cpu_and_torchs_build():
    info = cpu_info()
    assert set(info) == {"model", "isa", "torch_capability", "blas", "torch"}
    assert info["torch"] == torch.__version__
    assert info["torch_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["blas"].split()[0] in torch.__config__.show()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        text = cpuinfo.read_text()
        assert f": {info['model']}" in text
        flags = next(line for line in text.splitlines() if line.startswith("flags")).split()
        assert info["isa"] == [f for f in ISA_FLAGS if f in flags]
