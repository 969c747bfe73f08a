#!/usr/bin/env bash
# The refilling map kernels under register caps (KernelOptions.cuda_registers) on the GPU: wall time,
# needed pixel-steps/s and bitwise sameness of the map, per (map, precision, t_max) at 1024².
# Usage: [CAPS=0,128,64] [INTEGRATOR=rk4] bash tools/gpu_registers.sh OUTDIR   (cap 0: the compiler's choice; needs `import warp` and `import dpwarp`)
set -uo pipefail
out=${1:?usage: gpu_registers.sh OUTDIR}; mkdir -p "$out"; out=$(cd "$out" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv,noheader | tee "$out/gpu.txt"
timeout ${LIMIT:-240} python - "${D:-cuda:0}" "$out/registers.json" "${CAPS:-0,128,64}" "${INTEGRATOR:-rk4}" <<'PY' 2>&1 | grep -v "^Module" | tee "$out/registers.txt"
import json, sys
from tools.lab.driver_rows import register_rows
caps = [int(c) for c in sys.argv[3].split(",")]
cases = [("flip", "float32", 100.0), ("flip", "float32", 10000.0), ("flip", "float64", 100.0),
         ("ftle", "float64", 20.0), ("energy", "float32", 20.0)]
rows = []
for case in cases:
    rows += register_rows(sys.argv[1], 1024, [case], caps, 2, lambda m: print(m, flush=True), integrator=sys.argv[4])
    with open(sys.argv[2], "w") as f:
        json.dump(rows, f, indent=1)
PY
echo "done: $out"
