#!/usr/bin/env bash
# The advance driver on a GPU (< 4 min on an H100): every map kind's rate (1024², t_max 20, float32
# and float64), the flip map with lane refill off/on at t_max 100 and 10000 (effective rate = pixel-steps
# needed / wall time, against the same kernel's fixed-length rate; useful lane fraction counted by the
# kernel), and Wikipedia's t_max = 10000 map (rod, 1024²) with 512 and 2048 refill threads per SM
# (the default 1024 is in the bench rows).  Most of the time is NVRTC compiling ~20 modules.
# Usage: [BUDGET=seconds] bash tools/gpu_driver.sh OUTDIR   (needs `import warp` and `import dpwarp` to work)
set -uo pipefail
out=${1:?usage: gpu_driver.sh OUTDIR}; mkdir -p "$out"; out=$(cd "$out" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
D=${D:-cuda:0}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/gpu.txt"
timeout $(( ${BUDGET:-140} + 50 )) python -m tools.lab.driver --device "$D" --repeats 2 --budget ${BUDGET:-140} --out "$out/bench_driver" 2>&1 \
  | grep -v "^Module" | tee "$out/bench_driver.txt"
timeout 50 python - "$D" <<'PY' 2>&1 | grep -v "^Module" | tee "$out/refill_threads.txt"
import os, subprocess, sys
code = r'''
import sys, time
from dpwarp.flipmap import compute_flip_map
from dpwarp.params import RunParams
p = RunParams(model="rod", res=1024, t_max=10000.0, dt=0.01, precision="float32")
compute_flip_map(p.replace(res=64, t_max=1.0), sys.argv[1])
r = compute_flip_map(p, sys.argv[1])
print(f"threads/SM {sys.argv[2]:>5}: flip 1024² t_max 10000 float32 {r.elapsed_s:6.2f} s, {r.steps_per_second:.3e} needed pixel-steps/s")
'''
for n in ("512", "2048"):
    env = dict(os.environ, DPWARP_REFILL_THREADS_PER_SM=n)
    try:
        subprocess.run([sys.executable, "-c", code, sys.argv[1], n], env=env, timeout=24)
    except subprocess.TimeoutExpired:
        print(f"threads/SM {n}: over 24 s, stopped")
PY
# the same refill rows with the engine's ordinary 0.25 s launches (the refilling default is 10 ms)
timeout 100 env DPWARP_REFILL_LAUNCH_S=0.25 python -c "
import sys
from tools.lab.driver_rows import refill_rows
refill_rows(sys.argv[1], 1024, (100.0, 10000.0), 1, lambda m: print('launch 0.25 s:', m, flush=True))" "$D" 2>&1 \
  | grep -v "^Module" | tee "$out/refill_long_launches.txt"
echo "done: $out"
