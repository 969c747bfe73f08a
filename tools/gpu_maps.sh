#!/usr/bin/env bash
# Sensitivity maps on a GPU: every map at R² (default 1024²) in float64/float32, and a 9-panel FTLE atlas,
# then a table of wall time, compute time, pendulum-steps and steps/s, and the tangent-step cost ratios.
# Usage: D=cuda:0 R=1024 AR=256 bash tools/gpu_maps.sh OUTDIR
set -uo pipefail
D=${D:-cuda:0}; R=${R:-1024}; AR=${AR:-256}; O=${1:?usage: gpu_maps.sh OUTDIR}/maps; mkdir -p "$O"; O=$(cd "$O" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
A="--res $R --t-max 100 --dt 0.01 --model point --device $D --discard-tiles --quiet"
b(){ n=$1; shift; s=$(date +%s.%N); python scripts/flipmap.py $A --out $O/$n "$@" >$O/$n.log 2>&1 || echo "$n FAILED: $(tail -1 $O/$n.log)"; echo "$s $(date +%s.%N)" >$O/$n.wall; rm -f $O/$n.npy $O/$n.status.npy; }
for p in float64 float32; do for m in flip energy ftle trust; do b ${m}_$p --map $m --precision $p; done; done
b horizon_float64 --map horizon
b ftle-twin_float64 --map ftle --ftle-method twin
b trust-fp64ref_float32 --map trust --precision float32 --trust-ref fp64
b trust-state_float64 --map trust --trust-on state
s=$(date +%s); python scripts/atlas.py --map ftle --sweep m2/m1=0.5,1,2 --sweep l2/l1=0.5,1,2 --res $AR --t-max 100 --model point --device $D --out $O/atlas_ftle >$O/atlas.log 2>&1 || echo "atlas FAILED: $(tail -1 $O/atlas.log)"; echo "atlas 9 panels ${AR}^2: $(( $(date +%s)-s )) s wall"
python - $O <<'PY'
import json,glob,os,sys
o=sys.argv[1]; M={}
print(f"{'run':<22}{'device':<30}{'wall s':>8}{'compute s':>10}{'pend-steps':>11}{'steps/s':>10}")
for f in sorted(glob.glob(o+'/*.json')):
    n=os.path.basename(f)[:-5]
    if not os.path.exists(f'{o}/{n}.wall'): continue
    m=M[n]=json.load(open(f)); a,b=map(float,open(f'{o}/{n}.wall').read().split())
    print(f"{n:<22}{m['device'][:29]:<30}{b-a:8.1f}{m['elapsed_s']:10.2f}{m['pendulum_steps']:11.3e}{m['pendulum_steps_per_s']:10.3e}")
r=lambda n:M[n]['pendulum_steps_per_s']
try:
    for p in ('float64','float32'):
        print(f"{p}: one tangent step costs {r('energy_'+p)/r('ftle_'+p):.2f}x an energy-map step, {r('flip_'+p)/r('ftle_'+p):.2f}x a flip-map step")
    print(f"float64: one tangent step costs {r('ftle-twin_float64')/r('ftle_float64'):.2f}x one twin-trajectory step")
except KeyError as e:
    print("missing run", e)
PY
