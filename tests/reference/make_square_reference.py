"""Write tests/reference/square_outputs.json: the bytes of every file a fixed set of small square
command-line runs and API calls writes, as SHA-256 digests.

Run from the repository root (``PYTHONPATH=$PWD python3 tests/reference/make_square_reference.py``).
The file was written by the code as it stood before maps could be W × H pixels (``--res W,H``);
``tests/test_square_reference.py`` checks that a square run still writes the same bytes: the
maps (``.npy``, ``.status.npy``), the images (``.png``, the labelled figure, the Deep Zoom
pyramid), the tile files and the tile store's manifest (its key, so the caches and resumes of
existing runs stay valid), and the JSON sidecars.  Fields that differ between two runs of the
same command are taken out of the JSON before it is hashed (:data:`VOLATILE`: the time, the
host, the rates, the versions) and the run's own folder is written ``OUT``.

When a change is meant to alter these outputs (a new JSON field, another message), write the
file again from the code before the change under test, then check the change against it.

Each case of :data:`CASES` is (name, command, arguments); the command is ``flipmap`` or
``atlas``, run in-process with the CPU's one-lane kernels (``DPWARP_CPU_LANES=1``, as the
default test suite sets it: the maps are the same bits for any lane count).
"""

import hashlib
import json
import os
import sys
from pathlib import Path

#: the settings every case shares: a few hundred steps, the CPU, no progress bar, 4² tiles so
#: that a run has several tiles (and a mirrored run several bands)
SMALL = ["--t-max", "6", "--dt", "0.02", "--device", "cpu", "--quiet", "--tile", "4"]

CASES = [
    # the flip map on the default (centred) window: mirrored, even and odd res, with the figure
    # and the pyramid on the odd one
    ("flip_mirrored_even", "flipmap", ["--res", "12"]),
    ("flip_mirrored_odd", "flipmap", ["--res", "13", "--figure", "--pyramid", "on"]),
    # every pixel integrated, bands; an off-centre window (no mirror), odd res
    ("flip_full_bands", "flipmap", ["--res", "12", "--no-symmetry", "--render", "bands"]),
    ("flip_offcentre_odd", "flipmap", ["--res", "11", "--center", "0.3,-0.2", "--span", "1.5,2.5", "--figure"]),
    # the sensitivity maps through the same command: FTLE (mirrored, odd), trust (full)
    ("ftle_mirrored_odd", "flipmap", ["--res", "13", "--map", "ftle", "--figure"]),
    ("trust_full", "flipmap", ["--res", "12", "--map", "trust", "--no-symmetry"]),
    # an atlas of two panels
    ("atlas_energy", "atlas", ["--res", "12", "--map", "energy", "--sweep", "model=point,rod"]),
]

#: JSON fields (at any depth) that differ between two runs of one command
VOLATILE = {"created", "elapsed_s", "pendulum_steps_per_s", "host", "python", "dpwarp_version", "warp_version",
            "device", "device_name", "steps_per_s", "seconds", "elapsed"}


def _scrub(obj, out: str):
    if isinstance(obj, dict):
        return {k: _scrub(v, out) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_scrub(v, out) for v in obj]
    if isinstance(obj, str):
        return obj.replace(out, "OUT")
    return obj


def digest(path: Path, out: str) -> str:
    """SHA-256 of a file's bytes; of a JSON file, of its canonical form without :data:`VOLATILE`."""
    data = path.read_bytes()
    if path.suffix == ".json":
        data = json.dumps(_scrub(json.loads(data), out), sort_keys=True).encode()
    return hashlib.sha256(data).hexdigest()


def run_case(case, folder: Path) -> dict:
    """Run one case with its outputs in ``folder`` (empty); ``{relative path: digest}`` of every file."""
    from dpwarp.cli.atlas import entry as atlas_entry
    from dpwarp.cli.flipmap import entry as flipmap_entry

    name, command, args = case
    entry = flipmap_entry if command == "flipmap" else atlas_entry
    code = entry([*SMALL, *args, "--out", str(folder / "m")])
    if code != 0:
        raise RuntimeError(f"{name}: exit {code}")
    return {str(p.relative_to(folder)): digest(p, str(folder))
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != "lock"}


def api_digests() -> dict:
    """Digests of the Python API's outputs of one square map: values, status, image, figure."""
    import numpy as np

    from dpwarp.maps import compute_map
    from dpwarp.params import RunParams

    r = compute_map("flip", RunParams(res=15, t_max=6.0, dt=0.02), device="cpu", tile_size=4)
    return {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()
            for k, v in (("values", r.values), ("status", r.status), ("image", r.image()), ("figure", r.figure()))}


def write(path):
    import tempfile

    os.environ.setdefault("DPWARP_CPU_LANES", "1")
    out = {}
    for case in CASES:
        with tempfile.TemporaryDirectory() as d:
            out[case[0]] = run_case(case, Path(d))
            print(case[0], len(out[case[0]]), "files", file=sys.stderr)
    out["api_flip_15"] = api_digests()
    Path(path).write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    write(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "square_outputs.json"))
