"""The machine a run records (summary.json, throughput rows), read from hand-made /proc/cpuinfo
texts whose answers are known, and the fields torch reports about its own build."""

import torch

from chapter_trl.machine import describe_cpu, first_processor

# two processors of a Zen 4 as Linux prints them (flags cut short), the second's fields differ
ZEN4 = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 9R14
flags\t\t: fpu sse2 avx2 avx512f avx512_bf16 avx512vl
flags\t\t: a repeated key, which the first occurrence wins over

processor\t: 1
vendor_id\t: GenuineIntel
model name\t: another CPU
flags\t\t: amx_tile amx_bf16
"""

# an Intel Sapphire Rapids: AMX, listed in ISA_FLAGS' order whatever the order in the text
SPR = """processor\t: 0
vendor_id\t: GenuineIntel
model name\t: Intel(R) Xeon(R) Platinum 8488C
flags\t\t: amx_bf16 amx_tile avx512_bf16 avx512f avx2 sse4_2
"""


def test_the_first_processors_block_is_read_and_the_first_of_a_repeated_key_wins():
    cpu = first_processor(ZEN4)
    assert cpu["vendor_id"] == "AuthenticAMD"
    assert cpu["model name"] == "AMD EPYC 9R14"
    assert cpu["flags"] == "fpu sse2 avx2 avx512f avx512_bf16 avx512vl"
    assert first_processor("") == {}


def test_the_recorded_isa_is_the_flags_that_change_matmul_kernels_in_a_fixed_order():
    assert describe_cpu(first_processor(ZEN4))["isa"] == ["avx2", "avx512f", "avx512_bf16"]
    spr = describe_cpu(first_processor(SPR))
    assert spr["model"] == "Intel(R) Xeon(R) Platinum 8488C"
    assert spr["isa"] == ["avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16"]
    assert describe_cpu(first_processor("processor\t: 0\nflags\t\t: sse2\n"))["isa"] == []


def test_torchs_fields_are_torchs_own():
    info = describe_cpu({})
    assert info["torch"] == torch.__version__
    assert info["torch_capability"] == torch.backends.cpu.get_cpu_capability()
    blas = info["blas"].split()
    assert f"BLAS_INFO={blas[0]}" in torch.__config__.show()
    if blas[0] == "mkl":  # "mkl 2024.2": the version torch's build names
        assert f"Math Kernel Library Version {blas[1]}" in torch.__config__.show()
