"""tools/cuda_prebuild.py's report of each CUDA kernel's registers and stack frame, read from the
cubin NVRTC builds (warp-lang ships NVRTC: no GPU needed)."""

import importlib.util
from pathlib import Path

import pytest
import warp as wp

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("cuda_prebuild", ROOT / "tools" / "cuda_prebuild.py")
assert spec is not None and spec.loader is not None
prebuild = importlib.util.module_from_spec(spec)
spec.loader.exec_module(prebuild)

probe = wp.get_module("warp_kelvin_tests.cuda_resources_probe")


@wp.kernel(module=probe)
def scale(x: wp.array(dtype=wp.float32), y: wp.array(dtype=wp.float32)):
    i = wp.tid()
    y[i] = x[i] * 2.0


@wp.kernel(module=probe)
def indexed(x: wp.array(dtype=wp.float32), k: wp.array(dtype=wp.int32), y: wp.array(dtype=wp.float32)):
    # a local array of 64 floats indexed at run time lives in local memory: a stack frame
    i = wp.tid()
    v = wp.vector(length=64, dtype=wp.float32)
    for j in range(64):
        v[j] = x[i] + float(j)
    y[i] = v[k[i] % 64]


def test_registers_and_stack_frames_of_a_cubin(tmp_path):
    paths = wp.compile_aot_module(probe, arch=90, module_dir=tmp_path, use_ptx=False)
    cubin = next(p for p in paths if str(p).endswith(".cubin"))
    found = prebuild.kernel_resources(cubin.read_bytes())
    kernels = {name: r for name, r in found.items() if "registers" in r}
    plain = next(r for name, r in kernels.items() if "scale" in name)
    local = next(r for name, r in kernels.items() if "indexed" in name)
    assert 0 < plain["registers"] <= 32 and plain.get("frame", 0) == 0
    assert 0 < local["registers"] <= 255 and local["frame"] >= 64 * 4, found
    with pytest.raises(ValueError, match="ELF64"):
        prebuild.kernel_resources(b"not a cubin")
    with pytest.raises(ValueError, match="truncated"):
        prebuild.kernel_resources(cubin.read_bytes()[: len(cubin.read_bytes()) // 2])
