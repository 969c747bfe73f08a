#!/usr/bin/env bash
# Every GPU measurement of the project in one go, in priority order, each step bounded in time.
# Start it detached on the GPU machine and poll the log:
#   setsid nohup bash tools/gpu_session.sh /tmp/gpu > /tmp/gpu/session.log 2>&1 &
# Each step's full output is OUTDIR/STEP.log (sub-scripts write their own files under OUTDIR/STEP/);
# session.log holds each step's exit code, wall time and last lines; OUTDIR/DONE marks the end.
# Warp on the GPU machine has no CPU compiler, so only the CUDA half of the suite runs there.
set -uo pipefail
O=${1:?usage: gpu_session.sh OUTDIR}; mkdir -p "$O"; O=$(cd "$O" && pwd)
export PYTHONUNBUFFERED=1
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
step() {  # name, limit in seconds, command...
    local name=$1 lim=$2; shift 2
    [ -e "$O/SKIP_$name" ] && { echo "== $name skipped"; return; }
    local s=$(date +%s); echo "== $name (limit ${lim}s) start $(date -u +%T)"
    timeout "$lim" "$@" > "$O/$name.log" 2>&1; local rc=$?
    echo "== $name rc=$rc wall=$(( $(date +%s) - s ))s"; grep -v "^Module " "$O/$name.log" | tail -n "${TAIL:-30}"
}
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv,noheader
python -c "import warp as wp; wp.init(); print('warp', wp.__version__, wp.get_cuda_devices())" 2>&1 | grep -v "^Warp"
# the CUDA half of the suite, 8 processes (NVRTC compiles on the host's cores; pytest-xdist where present);
# TESTS narrows it (e.g. TESTS="tests/test_optimised_kernels.py tests/test_reference_maps.py")
X=$(python -c "import xdist" 2>/dev/null && echo "-n 8")
step driver 360 bash tools/gpu_driver.sh "$O/driver"
step tail 240 bash tools/gpu_tail.sh "$O/tail"
step registers 240 bash tools/gpu_registers.sh "$O/registers"
step bench_main 240 python -m dpwarp bench --suite main --device cuda:0 --budget 180 --out "$O/bench_main"
step cuda_tests 330 env DPWARP_TEST_DEVICES=cuda:0 python -m pytest -q $X -p no:cacheprovider -k cuda -rfE ${TESTS:-tests}
step bench_variants 200 python -m dpwarp bench --suite variants --device cuda:0 --budget 150 --out "$O/bench_variants"
step maps 200 bash tools/gpu_maps.sh "$O"
[ -f tools/gpu_adaptive.sh ] && step adaptive 240 bash tools/gpu_adaptive.sh "$O"
step animate 180 bash tools/gpu_animate.sh "$O"
step flipmaps 180 env SKIP_TESTS=1 bash tools/gpu_check.sh "$O/flipmaps"
step explore 100 python -m tools.explore_latency --device cuda:0 --view 1024 --tile-px 512 --t-max 100 --out "$O/explore_latency.json"
touch "$O/DONE"; echo "== all done $(date -u +%T)"
