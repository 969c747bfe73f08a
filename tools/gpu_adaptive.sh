#!/usr/bin/env bash
# Adaptive steps on a GPU: the adaptive tests on CUDA, then the equal-accuracy cost table
# (512² point-model flip map to t_max 30, flip times within 1e-8 of a dop853 reference on trusted
# pixels: fixed-step RK4 against dopri54 and dop853).  Bounded: 130 s + 100 s (the bench log
# keeps every row measured before a timeout).
# Usage: D=cuda:0 R=512 bash tools/gpu_adaptive.sh OUTDIR
set -uo pipefail
D=${D:-cuda:0}; R=${R:-512}; O=${1:?usage: gpu_adaptive.sh OUTDIR}/adaptive; mkdir -p "$O"; O=$(cd "$O" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
s=$(date +%s)
DPWARP_TEST_DEVICES=$D timeout 130 python -m pytest -q -k "adaptive and cuda" tests/test_adaptive.py >$O/tests.log 2>&1
echo "tests (rc $?, $(( $(date +%s)-s )) s): $(tail -1 $O/tests.log)"
s=$(date +%s)
timeout 100 python -m dpwarp bench --suite adaptive --res $R --device $D --out $O/bench >$O/bench.md 2>$O/bench.log
echo "bench (rc $?, $(( $(date +%s)-s )) s):"; cat $O/bench.log $O/bench.md
