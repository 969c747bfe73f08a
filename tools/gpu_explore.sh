#!/usr/bin/env bash
# Explorer tile latency on CUDA, request to pixels: a new 1024² view of the flip map at t_max 100
# (the target: about a second on an H100), with 256² and 512² tiles, float64 and float32, beside
# the baseline of compute_map on the same window in the same run; then the explorer's tests with
# the GPU present. Usage: bash tools/gpu_explore.sh OUTDIR   (each command is bounded by timeout)
set -uo pipefail
OUT=${1:?usage: tools/gpu_explore.sh OUTDIR}
mkdir -p "$OUT"; OUT=$(cd "$OUT" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
python3 -c "import aiohttp" 2>/dev/null || { echo "aiohttp is missing: pip install -e '.[explore]'" | tee "$OUT/explore_error.log"; exit 2; }
nvidia-smi > "$OUT/nvidia-smi.txt" 2>&1 || true
rc=0
run() {  # name, then the command
    local name=$1; shift
    echo "== $name: $*" | tee "$OUT/$name.log"
    timeout 290 "$@" >> "$OUT/$name.log" 2>&1 || { echo "== $name failed (exit $?)" | tee -a "$OUT/$name.log"; rc=1; }
    tail -n 4 "$OUT/$name.log"
}
for tp in 256 512; do
    run "explore_latency_f64_tile$tp" python3 -m tools.explore_latency --device cuda:0 --view 1024 --tile-px "$tp" \
        --t-max 100 --out "$OUT/explore_latency_f64_tile$tp.json"
done
run explore_latency_f32_tile256 python3 -m tools.explore_latency --device cuda:0 --view 1024 --tile-px 256 \
    --t-max 100 --precision float32 --out "$OUT/explore_latency_f32_tile256.json"
run explore_tests python3 -m pytest -q tests/test_explore.py tests/test_explore_browser.py
exit $rc
