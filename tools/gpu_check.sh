#!/usr/bin/env bash
# Proves the CUDA path on a GPU machine: the test suite on cuda:0, then flip maps at 1024² and 4096²
# in float32 and float64 on the GPU, and Wikipedia's t_max = 10000 image at 1024².
# Usage: bash tools/gpu_check.sh OUTDIR   (SKIP_TESTS=1: the flip maps only)   (needs `import warp` and `import dpwarp` to work)
set -uo pipefail
out=${1:?usage: gpu_check.sh OUTDIR}
mkdir -p "$out" /tmp/dpwarp-maps; out=$(cd "$out" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/gpu.txt"
# the device copy of Warp ships without its CPU compiler (warp-clang), so only the CUDA half of the
# suite runs there; the CPU half runs in CI
[ -n "${SKIP_TESTS:-}" ] || DPWARP_TEST_DEVICES=cuda:0 timeout ${TEST_TIMEOUT:-300} python -m pytest -q -p no:cacheprovider -k cuda -rf tests 2>&1 | tail -15 | tee "$out/pytest.txt"
run() {  # name, then flipmap args
  local name=$1; shift
  python scripts/flipmap.py --quiet --out "/tmp/dpwarp-maps/$name" "$@" || echo "$name FAILED"
  python - "$name" <<'PY'
import json, sys
m = json.load(open(f"/tmp/dpwarp-maps/{sys.argv[1]}.json"))
print(f"{sys.argv[1]:<24} {m['device']:<40} {m['elapsed_s']:8.2f} s  {m['pendulum_steps']:.3e} steps  {m['pendulum_steps_per_s']:.3e} steps/s  flipped {m['status_counts']['flipped']}")
PY
}
{
  run warmup --res 64 --t-max 1 --precision float32
  run warmup64 --res 64 --t-max 1 --precision float64
  for res in 1024 4096; do
    for prec in float32 float64; do run "gpu_${res}_${prec}" --res $res --precision $prec; done
  done
  run gpu_1024_wikipedia --res 1024 --precision float32 --t-max 10000 --render bands
} 2>&1 | tee "$out/flipmaps.txt"
cp /tmp/dpwarp-maps/gpu_1024_wikipedia.png "$out/" 2>/dev/null
