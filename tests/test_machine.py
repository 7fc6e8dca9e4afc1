"""What the benchmarks record of the CPU (warp_kelvin.apps.machine.cpu_name)."""

from warp_kelvin.apps.machine import cpu_name

_TWO_PROCESSORS = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 26
model\t\t: 2
model name\t: AMD EPYC
flags\t\t: fpu sse2 avx avx2 fma avx512f avx512vl

processor\t: 1
model name\t: something else
flags\t\t: fpu
"""


def test_the_first_processors_name_family_model_and_widest_simd():
    assert cpu_name(_TWO_PROCESSORS) == "AMD EPYC, family 26 model 2, AVX-512"


def test_avx2_without_avx512_and_no_simd_at_all():
    text = "model name\t: Zen 3 part\ncpu family\t: 25\nmodel\t\t: 1\nflags\t\t: sse2 avx avx2 fma\n"
    assert cpu_name(text) == "Zen 3 part, family 25 model 1, AVX2"
    assert cpu_name("model name\t: Plain\nflags\t\t: sse2\n") == "Plain"


def test_no_cpuinfo_falls_back_to_the_platform():
    assert cpu_name("") != ""
