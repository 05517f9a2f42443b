#!/usr/bin/env bash
# The CUDA checks on the GPU machine (device tool), after the wheels sit in /root/site:
# CUDA tests of the PZ engine and PZ-RNEA, then `waitr bench` on cuda:0 and on the CPU of the same
# machine, results into $OUT. Run from the repository root there.
set -uo pipefail
export PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
ln -sfn ../kernels waitr_warp/kernels   # the source tree imports like the installed package
PY="import site, sys; site.addsitedir('/root/site'); sys.path.insert(0, '.')"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$OUT/gpu.txt"
python3 -c "$PY
import pytest
sys.exit(pytest.main(['-q', '-rs', '-p', 'no:cacheprovider', 'tests/test_pz_algebra.py', 'tests/test_reach.py',
                      'tests/test_rnea.py', '-k', 'cuda']))" 2>&1 | tee "$OUT/cuda_tests.txt"
for dev in cuda:0 cpu; do
  python3 -c "$PY
from waitr_warp.bench import main
sys.exit(main(['--device', '$dev', '--json', '$OUT/bench_${dev%%:*}.json', '--repeats', '${REPEATS:-20}',
               '--nmono', '8,16', '--no-tightness']))" 2>&1 | tail -40 | tee "$OUT/bench_${dev%%:*}.txt"
done
