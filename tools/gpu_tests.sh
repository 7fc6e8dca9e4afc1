#!/usr/bin/env bash
# The kernel tests on cuda:0 (the device fixture's CUDA parameter), on a GPU machine that has only
# numpy and the wheels staged by `gpu-warp prepare pytest pluggy iniconfig packaging mpmath`.
set -euo pipefail
ln -sfn ../kernels warp_kelvin/kernels
python3 -m pip install -q --no-index --no-deps --target /tmp/extra .gpu/extra/*.whl
export PYTHONPATH="$PWD:/tmp/extra:${PYTHONPATH:-}"
python3 -m pytest -q -p no:cacheprovider -k "cuda" tests/test_reference_values.py tests/test_static_fields.py \
    tests/test_sharp.py tests/test_vector_fields.py tests/test_dynamic.py tests/test_calibration.py \
    tests/test_integrators.py tests/test_compound_precision.py tests/test_posing_device.py tests/test_dynamic_records.py tests/test_mixed_lanes.py \
    tests/test_static_lanes.py tests/test_dynamic_lanes.py
