# Sourced by tools/gpu_tests.sh and tools/gpu_bench.sh on a GPU machine: the kernel package made
# importable from the source tree, and a carried kernel-cache archive (.gpu/cache.tar.xz, made here
# with `python tools/cuda_prebuild.py CACHE && tar cJf .gpu/cache.tar.xz -C CACHE 1.20.1`) unpacked
# and used as Warp's kernel cache, so that the GPU spends its time running, not compiling.
ln -sfn ../kernels warp_kelvin/kernels
if [ -f .gpu/cache.tar.xz ] && [ -z "${WARP_CACHE_PATH:-}" ]; then
    mkdir -p /tmp/warp-cache && tar xJf .gpu/cache.tar.xz -C /tmp/warp-cache
    export WARP_CACHE_PATH=/tmp/warp-cache
fi
export PYTHONPATH="$PWD:${PYTHONPATH:-}"
