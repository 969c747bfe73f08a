#!/usr/bin/env bash
# Tiled path on one GPU: 4096² kill-and-resume byte comparison, tiled file == in-memory map, then a
# 16384² tiled run (t_max 100) with wall time, host peak RSS and GPU memory sampled every 100 ms.
# Usage: bash tools/gpu_scale.sh OUTDIR
set -u
OUT=${1:?usage: gpu_scale.sh OUTDIR}
W=/tmp/dps;mkdir -p $W $OUT;rm -rf $W/[ab]*;OUT=$(cd "$OUT" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
F="python scripts/flipmap.py --device cuda:0 --quiet";T="--res 4096 --tile 512";$F --res 64 --t-max 1 --out $W/warm
$F $T --out $W/a;$F $T --out $W/b & P=$!
until [ $(ls $W/b.tiles/tiles 2>/dev/null|grep -c tile$) -ge 16 ]||! kill -0 $P;do sleep 0.02;done;kill -9 $P;wait $P
K=$(ls $W/b.tiles/tiles|grep -c tile$);$F $T --out $W/b
cmp -s $W/a.npy $W/b.npy&&cmp -s $W/a.png $W/b.png&&R=identical||R=DIFFERENT;echo "4096² SIGKILLed at $K/64 tiles, resumed: npy+png $R"|tee $OUT/resume.txt
python -c "from dpwarp.flipmap import compute_flip_map as c;from dpwarp.params import RunParams as P;import numpy as n;print('4096² tiled file == in-memory map:',n.array_equal(n.load('$W/a.npy'),c(P(res=4096),'cuda:0',tile_size=512).values,equal_nan=True))"|tee -a $OUT/resume.txt
nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits -lms 100 >$OUT/gpumem.txt & S=$!
python -c 'import resource as r,subprocess as s,sys,time;t=time.time();c=s.call(sys.argv[1:]);print(f"rc={c} wall={time.time()-t:.1f} rss={r.getrusage(r.RUSAGE_CHILDREN).ru_maxrss>>10}")' timeout ${M16_TIMEOUT:-450} $F --res 16384 --pyramid on --force --out $W/m16|tee $OUT/m16.txt;kill $S
cp $W/m16.json $OUT/;python - $W $OUT <<'P'
import json,sys,cv2,numpy as n;W,O=sys.argv[1:];m=json.load(open(W+'/m16.json'));g=[int(x) for x in open(O+'/gpumem.txt') if x.strip()];w=dict(x.split('=') for x in open(O+'/m16.txt').read().split())
L=W+'/m16_files/10/';cv2.imwrite(O+'/preview1024.png',n.vstack([n.hstack([cv2.imread(f'{L}{c}_{r}.png') for c in range(4)]) for r in range(4)]))
print('| run | device | compute s | wall s | steps | steps/s | host peak RSS | GPU mem peak (at start) |\n|-|-|-|-|-|-|-|-|')
print(f"| 16384² t_max 100, tile {m['tile_size']}, {m['tiles']['computed_this_run']} tiles | {m['device']} | {m['elapsed_s']:.1f} | {w['wall']} | {m['pendulum_steps']:.3e} | {m['pendulum_steps_per_s']:.3e} | {w['rss']} MiB | {max(g)} MiB ({g[0]}) |")
P
cat $OUT/resume.txt
