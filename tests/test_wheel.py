"""The installed package, as a user gets it: build the wheel from the files a clean clone
holds, install it into a fresh virtual environment (offline: the dependencies come from
this interpreter's site-packages), then, from a folder outside the source tree, import
every module the source tree has and run every console script's ``--help``.

Fails when a (sub)package or the figures' font is missing from the wheel, when a module
imports something the wheel lacks, or when an entry point is broken; an editable install (what CI uses) cannot
show any of these."""

import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _source_files() -> list[Path]:
    """The files of a clean clone: tracked plus untracked-but-not-ignored (so new files count)."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                             capture_output=True, check=True, timeout=60).stdout
        names = [n for n in out.decode().split("\0") if n]
    except (OSError, subprocess.CalledProcessError):  # an unpacked sdist: every file but build output
        skip = {"__pycache__", ".git", "build", "dist", ".pytest_cache"}
        names = [str(p.relative_to(ROOT)) for p in ROOT.rglob("*")
                 if p.is_file() and not skip & set(p.relative_to(ROOT).parts) and not p.name.endswith(".egg-info")]
    # the PYTHONPATH link dpwarp/kernels -> ../kernels is not part of a clone
    return [ROOT / n for n in names if (ROOT / n).is_file() and not (ROOT / n).is_symlink()
            and not n.startswith("dpwarp/kernels/")]


def _expected_modules() -> set[str]:
    """Every module the source tree ships: dpwarp/**.py and kernels/**.py (as dpwarp.kernels)."""
    mods = set()
    for folder, package in ((ROOT / "dpwarp", "dpwarp"), (ROOT / "kernels", "dpwarp.kernels")):
        for p in folder.rglob("*.py"):
            rel = p.relative_to(folder)
            if folder.name == "dpwarp" and rel.parts[0] == "kernels" or "__pycache__" in rel.parts:
                continue
            if not all((folder / Path(*rel.parts[:k]) / "__init__.py").is_file() for k in range(len(rel.parts))):
                continue  # not inside a package
            parts = rel.with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods.add(".".join((package,) + parts))
    return mods


def _setuptools_ok() -> bool:
    try:
        return int(metadata.version("setuptools").split(".")[0]) >= 77
    except metadata.PackageNotFoundError:
        return False


def test_wheel_installs_every_module_and_command(tmp_path):
    src = tmp_path / "src"
    for f in _source_files():
        dst = src / f.relative_to(ROOT)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, dst)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PIP_REQUIRE_VIRTUALENV")}
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"

    def run(cmd, **kw):
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300, **kw)
        assert r.returncode == 0, f"{' '.join(map(str, cmd))} failed:\n{r.stdout}\n{r.stderr}"
        return r

    # build: offline with this interpreter's setuptools when it is new enough (the test extra pins it)
    isolation = [] if _setuptools_ok() else ["--use-pep517"]
    no_iso = ["--no-build-isolation"] if _setuptools_ok() else []
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", *no_iso, *isolation, "-q", "-w", str(tmp_path / "dist"),
         str(src)], cwd=tmp_path)
    (wheel,) = (tmp_path / "dist").glob("dpwarp-*.whl")
    # the figures' font ships with its licence (package data, not a module: nothing below would miss it)
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {"dpwarp/fonts/DejaVuSans.ttf", "dpwarp/fonts/LICENSE-DejaVu.txt"} <= names, sorted(names)

    # a fresh environment that sees this interpreter's packages (warp, numpy, opencv) but not dpwarp's source
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)])
    py = venv / "bin" / "python"
    if sys.prefix != sys.base_prefix:
        # run from a virtual environment: --system-site-packages reaches the base interpreter's
        # packages, not this environment's, so name this environment's site folders too (a
        # folder named in a .pth file has its own .pth files ignored: an editable dpwarp stays out)
        import site

        purelib = Path(run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
        (purelib / "outer-environment.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "-q", str(wheel)], cwd=tmp_path)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    expected = sorted(_expected_modules())
    check = textwrap.dedent(f"""
        import importlib, pkgutil, sys
        from importlib import metadata
        from pathlib import Path
        import dpwarp
        site = Path(sys.prefix).resolve()
        found = {{m.name for m in pkgutil.walk_packages(dpwarp.__path__, "dpwarp.")}} | {{"dpwarp"}}
        missing = sorted(set({expected!r}) - found)
        assert not missing, f"missing from the wheel: {{missing}}"
        for name in sorted(found):
            mod = importlib.import_module(name)
            where = Path(mod.__file__).resolve()
            assert site in where.parents, f"{{name}} imported from {{where}}, not from the installed wheel"
        assert dpwarp.__version__ == metadata.version("dpwarp"), dpwarp.__version__
        from dpwarp import RunParams, compute_flip_map, compute_map, integrate, MODELS, INTEGRATORS, MapOptions
        from dpwarp.cli import COMMANDS
        from dpwarp import figure, typeset
        font = typeset.font_path()
        assert site in font.parents and font.is_file(), f"figure font {{font}} is not the installed wheel's"
        label = figure.blank(30, 100)
        box = figure.put_text(label, "θ₁ [rad]", 2, 20)
        assert (label[box.slices()] < 128).any(), "the installed font draws no ink"
        scripts = [e.name for e in metadata.distribution("dpwarp").entry_points if e.group == "console_scripts"]
        print(" ".join(COMMANDS))
        print(" ".join(scripts))
    """)
    out = run([str(py), "-c", check], cwd=elsewhere).stdout.split("\n")
    commands, scripts = out[0].split(), out[1].split()
    assert "dpwarp" in scripts and {"flipmap", "atlas", "bench"} <= set(commands)
    for script in scripts:
        exe = str(venv / "bin" / script)
        assert "usage" in run([exe, "--help"], cwd=elsewhere).stdout
        if script == "dpwarp":
            for name in commands:
                assert "usage" in run([exe, name, "--help"], cwd=elsewhere).stdout, name
    assert "flipmap" in run([str(py), "-m", "dpwarp", "--help"], cwd=elsewhere).stdout
