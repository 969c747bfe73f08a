#!/usr/bin/env bash
# Videos on a GPU: the whole 1024² grid moving for 600 frames (H.264 MP4), the same as VP9 WebM, and a
# 1024² flip map growing over 600 frames; prints each run's wall time and where the time went
# (integration vs colouring vs host drawing vs encoding; the stages overlap), and stills of a few frames.
# Bounded: the runs have limits of 70, 60 and 45 s (under 3 min in all).
# Usage: D=cuda:0 R=1024 N=600 bash tools/gpu_animate.sh OUTDIR
# PyAV must be importable; without network, point AV_WHEEL at a wheel file (pip install --no-index).
set -uo pipefail
D=${D:-cuda:0}; R=${R:-1024}; N=${N:-600}; O=${1:?usage: gpu_animate.sh OUTDIR}/animate; mkdir -p "$O"; O=$(cd "$O" && pwd)
cd "$(dirname "$0")/.."; export PYTHONPATH=$PWD${PYTHONPATH:+:$PYTHONPATH}  # tools/ and dpwarp/ importable
if ! python3 -c "import av" 2>/dev/null; then
    if [ -n "${AV_WHEEL:-}" ]; then python3 -m pip install -q --no-index "$AV_WHEEL" || exit 1
    else echo "PyAV is not installed: pip install av (or AV_WHEEL=path/to/av-*.whl)"; exit 1; fi
fi
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader 2>/dev/null | head -1
FPS=30; SEC=$(python3 -c "print($N/$FPS)")
A="--res $R --fps $FPS --seconds $SEC --device $D"
v(){ lim=$1; n=$2; shift 2; s=$(date +%s.%N); timeout $lim python3 scripts/animate.py $A --out "$O/$n" "$@" >"$O/$n.log" 2>&1 \
       || echo "$n FAILED: $(tail -1 "$O/$n.log")"; echo "$n: $(python3 -c "print(f'{$(date +%s.%N)-$s:.1f}')") s wall (process)"; }
v 70 grid_f64.mp4 --t-max 40
v 60 grid_f64.webm --t-max 40 --preset faster
v 45 flip_f64.mp4 --mode flip --t-max 100
python3 - "$O" <<'PY'
import glob, json, os, sys
o = sys.argv[1]
print(f"{'video':<16}{'device':<28}{'frames':>7}{'wall s':>8}{'integr s':>9}{'colour s':>9}{'compose s':>10}{'encode s':>9}{'fps':>7}{'steps/s':>10}{'MB':>7}")
for f in sorted(glob.glob(o + "/*.*.json")):
    m = json.load(open(f)); t = m["timings"]; v = m["video"]
    mb = os.path.getsize(os.path.join(o, v["file"])) / 1e6
    rate = t["pendulum_steps_per_s_integrating"] or 0
    print(f"{v['file']:<16}{m['device'][:27]:<28}{t['frames']:>7}{t['wall_s']:8.2f}{t['integrate_s']:9.2f}{t['colour_s']:9.2f}"
          f"{t['compose_s']:10.2f}{t['encode_s']:9.2f}{t['frames_per_s']:7.1f}{rate:10.2e}{mb:7.1f}")
try:  # a few frames as PNGs, to look at
    from dpwarp.videofile import probe
    import cv2
    for name in ("grid_f64.mp4", "flip_f64.mp4"):
        p = os.path.join(o, name)
        if os.path.exists(p):
            n = json.load(open(p + ".json"))["video"]["frames"]
            info, fr = probe(p, keep=(0, n // 4, n - 1))
            for i, img in fr.items():
                cv2.imwrite(os.path.join(o, f"{name[:-4]}_{i:03d}.png"), img[:, :, ::-1])
except Exception as e:
    print("stills skipped:", e)
PY
