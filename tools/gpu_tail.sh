#!/usr/bin/env bash
# A flip map's wall time on the GPU beside its floors (tools/tail_bound.py): the occupancy curve,
# the 1024² rod maps at t_max 100 and 10000 with their per-pixel steps, then the refill rows
# (effective ÷ fixed-length rate, useful lanes, the CUDA C early exit).  About 2 min on an H100.
# Usage: bash tools/gpu_tail.sh OUTDIR   (needs `import warp` and `import dpwarp` to work)
set -uo pipefail
out=${1:?usage: gpu_tail.sh OUTDIR}; mkdir -p "$out"; out=$(cd "$out" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
D=${D:-cuda:0}
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv,noheader | tee "$out/gpu.txt"
timeout 200 python -m tools.tail_bound measure --device "$D" --out "$out" 2>&1 | grep -v "^Module" | tee "$out/measure.txt"
python -m tools.tail_bound report "$out" | tee "$out/report.md"
timeout 120 python -c "
import sys
from tools.lab.driver_rows import refill_rows
refill_rows(sys.argv[1], 1024, (100.0, 10000.0), 3, lambda m: print(m, flush=True))" "$D" 2>&1 \
  | grep -v "^Module" | tee "$out/refill_rows.txt"
echo "done: $out"
