"""Compile warp-kelvin's CUDA kernels ahead of time, on any machine (no GPU needed: Warp ships
NVRTC), into a kernel-cache folder that a GPU machine can use as WARP_CACHE_PATH.

    python tools/cuda_prebuild.py CACHE_DIR [--arch 90] [--ptx] [--modules grab,integrators]

The first CUDA build of the general kernel takes minutes; with the cache carried along, a lent
GPU spends its time running, not compiling. The module hashes match when both sides run the same
warp-lang version and the same kernel sources.
"""

import argparse
import importlib
import os
import sys
import time


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cache_dir")
    parser.add_argument("--arch", type=int, default=90, help="SM architecture (90: H100/H200)")
    parser.add_argument("--ptx", action="store_true", help="also write PTX (used when the driver is older than NVRTC)")
    parser.add_argument("--modules", default="grab,integrators")
    args = parser.parse_args(argv)
    os.makedirs(args.cache_dir, exist_ok=True)

    import warp as wp

    wp.config.kernel_cache_dir = os.path.abspath(args.cache_dir)
    wp.init()
    for name in args.modules.split(","):
        module = importlib.import_module(f"warp_kelvin.kernels.{name}")
        for use_ptx in ([False, True] if args.ptx else [False]):
            t0 = time.perf_counter()
            paths = wp.compile_aot_module(module, arch=args.arch, use_ptx=use_ptx)
            print(f"{name}: {', '.join(p.name for p in paths)} in {time.perf_counter() - t0:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
