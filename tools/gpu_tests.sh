#!/usr/bin/env bash
# The kernel tests on cuda:0 (the device fixture's CUDA parameter), on a GPU machine that has only
# numpy, pytest and mpmath (its image has them; wheels staged in .gpu/extra, if any, are installed).
# To spend no device time compiling, build the CUDA kernels here first
# (python tools/cuda_prebuild.py CACHE && tar cJf .gpu/cache.tar.xz -C CACHE 1.20.1): the archive,
# if present, is unpacked and used as the kernel cache.
set -euo pipefail
ln -sfn ../kernels warp_kelvin/kernels
if compgen -G ".gpu/extra/*.whl" >/dev/null; then
    python3 -m pip install -q --no-index --no-deps --target /tmp/extra .gpu/extra/*.whl
fi
if [ -f .gpu/cache.tar.xz ]; then
    mkdir -p /tmp/warp-cache && tar xJf .gpu/cache.tar.xz -C /tmp/warp-cache
    export WARP_CACHE_PATH=/tmp/warp-cache
fi
export PYTHONPATH="$PWD:/tmp/extra:${PYTHONPATH:-}"
python3 -m pytest -q -p no:cacheprovider -k "cuda" "$@" tests/test_reference_values.py tests/test_static_fields.py \
    tests/test_sharp.py tests/test_vector_fields.py tests/test_dynamic.py tests/test_calibration.py \
    tests/test_integrators.py tests/test_compound_precision.py tests/test_posing_device.py tests/test_dynamic_records.py \
    tests/test_mixed_lanes.py tests/test_static_lanes.py tests/test_dynamic_lanes.py
