"""OutputPlan, the one way every command writes its outputs: checked before any work,
committed all or nothing, a killed run's temporaries removed by the next run."""

import os
import subprocess
import sys

import pytest

from dpwarp.output import OutputError, OutputPlan, temp_tag


def _temporaries(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_a_folder_in_the_way_is_refused_when_the_plan_is_made(tmp_path):
    (tmp_path / "m.png").mkdir()
    with pytest.raises(OutputError, match="m.png"):
        OutputPlan(tmp_path / "m", ["m.png", "m.json"])
    (tmp_path / "n.tiles").write_text("not a folder")
    with pytest.raises(OutputError, match="n.tiles"):
        OutputPlan(tmp_path / "n", ["n.png"], checked=["n.tiles"])
    (tmp_path / "o_files").write_text("not a folder")
    with pytest.raises(OutputError, match="o_files"):
        OutputPlan(tmp_path / "o", ["o.png"], ["o_files"])


def test_outputs_are_committed_together(tmp_path):
    with OutputPlan(tmp_path / "m", ["m.json", "m.png"], ["m_files"]) as plan:
        plan.write("m.json", b"{}")
        plan.write("m.png", b"png")
        (plan.temp_dir("m_files") / "0.txt").write_text("tile")
        assert not (tmp_path / "m.json").exists()  # nothing under a final name before the commit
        written = plan.commit()
    assert [p.name for p in written] == ["m.json", "m.png", "m_files"]
    assert (tmp_path / "m.png").read_bytes() == b"png" and (tmp_path / "m_files" / "0.txt").is_file()
    assert _temporaries(tmp_path) == []


def test_a_failure_keeps_the_old_outputs_and_leaves_no_temporary(tmp_path):
    for name in ("m.json", "m.png"):
        (tmp_path / name).write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with OutputPlan(tmp_path / "m", ["m.json", "m.png"]) as plan:
            plan.write("m.json", b"new")
            raise RuntimeError("the run failed before its PNG")
    assert (tmp_path / "m.json").read_bytes() == (tmp_path / "m.png").read_bytes() == b"old"
    assert _temporaries(tmp_path) == []


def test_a_name_outside_the_plan_is_refused(tmp_path):
    plan = OutputPlan(tmp_path / "m", ["m.json"])
    with pytest.raises(ValueError, match="m.png"):
        plan.temp_file("m.png")


def test_a_killed_runs_temporaries_go_and_a_live_runs_stay(tmp_path):
    """The plan deletes the temporaries of its outputs whose writing process is gone, and none
    of a process still running or of another prefix."""
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    dead = int(gone.stdout)
    tag = temp_tag(tmp_path / "m")
    killed = tmp_path / f".m.png.dpw-{tag}-{dead}-0123abcd.tmp"
    live = tmp_path / f".m.png.dpw-{tag}-{os.getpid()}-4567cdef.tmp"
    other = tmp_path / f".n.png.dpw-{temp_tag(tmp_path / 'n')}-{dead}-89abcdef.tmp"
    for p in (killed, live, other):
        p.write_bytes(b"partial")
    OutputPlan(tmp_path / "m", ["m.png"])
    assert not killed.exists() and live.exists() and other.exists()
