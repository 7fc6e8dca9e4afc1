#!/usr/bin/env bash
# The kernel tests on cuda:0 (the device fixture's CUDA parameter), on a GPU machine that has only
# numpy, pytest and mpmath (its image has them; wheels staged in .gpu/extra, if any, are installed).
# A carried kernel cache is used as tools/gpu_env.sh says.
set -euo pipefail
if compgen -G ".gpu/extra/*.whl" >/dev/null; then
    python3 -m pip install -q --no-index --no-deps --target /tmp/extra .gpu/extra/*.whl
fi
export PYTHONPATH="/tmp/extra:${PYTHONPATH:-}"
source "$(dirname "$0")/gpu_env.sh"
python3 -m pytest -q -p no:cacheprovider -k "cuda" "$@" tests/test_reference_values.py tests/test_static_fields.py \
    tests/test_sharp.py tests/test_vector_fields.py tests/test_dynamic.py tests/test_calibration.py \
    tests/test_integrators.py tests/test_compound_precision.py tests/test_posing_device.py tests/test_dynamic_records.py \
    tests/test_mixed_lanes.py tests/test_static_lanes.py tests/test_dynamic_lanes.py tests/test_vertex_order.py
