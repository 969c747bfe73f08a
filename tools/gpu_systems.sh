#!/usr/bin/env bash
# Systems of any number of links on a GPU, in priority order, each step bounded in time:
# the CUDA tests of the generated systems, their maps (and the value maps' trust maps) and the flips inside a step; the systems
# bench (every built-in's flip map, the two-link ones hand-written and generated, one run);
# a triple-pendulum flip volume (default 256³, t_max 20, float32) timed, in slabs and one slice at a
# time (the two compared byte for byte); Wikipedia's map (rod 1024²,
# t_max 10⁴, float32 and float64, twice each) timed; the main bench.
# Usage: D=cuda:0 R=256 bash tools/gpu_systems.sh OUTDIR   (OUTDIR/systems/*.log, *.json)
#        ONLY="tests bench_systems" runs only the named steps (one device call is limited to 600 s)
set -uo pipefail
D=${D:-cuda:0}; R=${R:-256}; O=${1:?usage: gpu_systems.sh OUTDIR}/systems; mkdir -p "$O"; O=$(cd "$O" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}
export PYTHONUNBUFFERED=1
run() {  # name, limit in seconds, command...
    local name=$1 lim=$2; shift 2; local s=$(date +%s)
    if [ -n "${ONLY:-}" ] && [[ " $ONLY " != *" $name "* ]]; then return; fi
    timeout "$lim" "$@" > "$O/$name.log" 2>&1; local rc=$?
    echo "== $name rc=$rc wall=$(( $(date +%s) - s ))s"; grep -v "^Module " "$O/$name.log" | tail -n "${TAIL:-12}"
}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
X=$(python -c "import xdist" 2>/dev/null && echo "-n 8")
T_FILES="tests/test_systems.py tests/test_chain_maps.py tests/test_grazes.py tests/test_flip.py tests/test_reference_maps.py tests/test_megno.py tests/test_lyapunov.py tests/test_section.py tests/test_tangent.py tests/test_sensitivity_maps.py tests/test_value_trust.py tests/test_volume.py"
count() { echo "$1: $(grep -c ' PASSED' "$O/$1.log") passed, $(grep -c ' FAILED' "$O/$1.log") failed, $(grep -c ' SKIPPED' "$O/$1.log") skipped"; grep ' FAILED' "$O/$1.log" | head -20; }
# the default suite's CUDA cases first, then the variant matrix's (each test's line is logged as it
# ends, so a step cut by its time limit still says what passed)
run tests ${LIM_TESTS:-240} env DPWARP_TEST_DEVICES=$D python -m pytest -v $X -p no:cacheprovider -o addopts= -m "not slow and not matrix" -k cuda -rfE $T_FILES
[ -f "$O/tests.log" ] && count tests
run tests_matrix ${LIM_MATRIX:-240} env DPWARP_TEST_DEVICES=$D python -m pytest -v $X -p no:cacheprovider -o addopts= -m "matrix and not slow" -k cuda -rfE $T_FILES
[ -f "$O/tests_matrix.log" ] && count tests_matrix
run volume 120 python -m dpwarp volume --system triple --res $R --t-max 20 --precision float32 --device $D \
    --out "$O/volume" --quiet
[ -f "$O/volume.json" ] && python -c "import json; d=json.load(open('$O/volume.json')); print('volume', d['shape'], 'elapsed_s', round(d['elapsed_s'], 2), 'steps/s', d['pendulum_steps_per_s'])" 2>&1
run volume_alone 150 python -m dpwarp volume --system triple --res $R --t-max 20 --precision float32 --device $D \
    --out "$O/volume_alone" --slab 1 --quiet
for v in volume volume_alone; do [ -f "$O/$v.json" ] && python -c "import json; d=json.load(open('$O/$v.json')); print('$v', d['shape'], 'slab', d.get('slab_slices'), 'elapsed_s', round(d['elapsed_s'], 2), 'steps/s', d['pendulum_steps_per_s'])" 2>&1; done
[ -f "$O/volume_alone.npy" ] && cmp "$O/volume.npy" "$O/volume_alone.npy" && cmp "$O/volume.status.npy" "$O/volume_alone.status.npy" && echo "volume: slabs and slices alone byte-identical"
run wikipedia 90 python -c "
import sys
from dpwarp.flipmap import compute_flip_map
from dpwarp.params import RunParams
for prec in ('float32', 'float64'):
    p = RunParams(model='rod', res=1024, t_max=10000.0, precision=prec)
    compute_flip_map(p.replace(res=64, t_max=1.0), sys.argv[1], progress=False)
    for _ in range(2):
        r = compute_flip_map(p, sys.argv[1], progress=False)
        print(f'Wikipedia rod 1024² t_max 1e4 {prec}: {r.elapsed_s:.3f} s, {r.steps_per_second:.3e} needed pixel-steps/s', flush=True)
" $D
# Poincaré section: ORB orbits (default 10⁶) × 1000 crossings, rk4 dt 0.01 (target: about a minute on an H100)
run section ${LIM_SECTION:-200} python -m dpwarp section --orbits ${ORB:-1000000} --per-orbit 1000 --device $D \
    --out "$O/section" --quiet
[ -f "$O/section.json" ] && python -c "import json; d=json.load(open('$O/section.json')); print('section', {k: d.get(k) for k in ('orbits', 'crossings', 'orbits_complete', 'elapsed_s', 'pendulum_steps_per_s', 'crossings_per_s')})" 2>&1
run bench_systems 200 python -m dpwarp bench --suite systems --device $D --budget 150 --out "$O/bench_systems"
run bench_main 200 python -m dpwarp bench --suite main --device $D --budget 150 --out "$O/bench_main"
