"""Outputs never touch inputs: every command refuses an output that is (or resolves to) the
input, lies in an input bag directory, or is not a regular file, with one line and exit 2;
a run that fails leaves none of its outputs behind."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bgrerun.cli.main import main
from bgrerun.outputs import OutputError, Staging, check_outputs
from bgrerun.synth.generators import make_scene
from readers.writers import write_recording


@pytest.fixture(scope="module")
def scene():  # type: ignore[no-untyped-def]
    return make_scene("street", rng=np.random.default_rng(3), noise="realistic")


@pytest.fixture
def mcap(scene, tmp_path: Path) -> Path:  # type: ignore[no-untyped-def]
    return write_recording(tmp_path / "a.mcap", scene.recording.segments, layout="mcap-ros2")


@pytest.fixture
def bagdir(scene, tmp_path: Path) -> Path:  # type: ignore[no-untyped-def]
    return write_recording(tmp_path / "bag", scene.recording.segments, layout="ros2bag-sqlite3")


def _digest(path: Path) -> str:
    if path.is_dir():
        return "".join(_digest(p) + p.name for p in sorted(path.rglob("*")) if p.is_file())
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _refused(args: list[str], capsys, *must_say: str) -> str:  # type: ignore[no-untyped-def]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("bgrerun: error: ")
    for word in must_say:
        assert word in err[0], err[0]
    return err[0]


@pytest.mark.parametrize(("command", "flag"), [("analyze", "--json"), ("analyze", "--rrd"),
                                               ("inspect", "--json"), ("annotate", None)])
def test_the_input_as_output_is_refused(command, flag, mcap, capsys) -> None:  # type: ignore[no-untyped-def]
    before = _digest(mcap)
    args = [command, str(mcap)] + ([flag, str(mcap)] if flag else [str(mcap), "--force"])
    _refused(args, capsys, str(mcap), "is the input")
    assert _digest(mcap) == before


@pytest.mark.parametrize("link", ["hard", "symbolic"])
def test_a_link_to_the_input_is_the_input(link, mcap, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    before = _digest(mcap)
    alias = tmp_path / "alias.json"
    (os.link if link == "hard" else os.symlink)(mcap, alias)
    _refused(["analyze", str(mcap), "--json", str(alias)], capsys, "is the input")
    assert _digest(mcap) == before
    assert alias.exists()


def test_outputs_inside_a_bag_directory_are_refused(bagdir, capsys) -> None:  # type: ignore[no-untyped-def]
    before = _digest(bagdir)
    db3 = next(bagdir.glob("*.db3"))
    _refused(["analyze", str(bagdir), "--json", str(db3)], capsys, "inside the input directory")
    _refused(["analyze", str(db3), "--json", str(bagdir / "new.json")], capsys,
             "inside the input directory")
    _refused(["inspect", str(bagdir), "--json", str(bagdir / "x.json")], capsys,
             "inside the input directory")
    assert _digest(bagdir) == before
    assert not (bagdir / "new.json").exists()


def test_a_fifo_output_is_refused_not_replaced(mcap, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    _refused(["analyze", str(mcap), "--json", str(fifo)], capsys, "FIFO")
    assert fifo.is_fifo()


def test_a_directory_output_is_refused(mcap, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "d").mkdir()
    _refused(["analyze", str(mcap), "--rrd", str(tmp_path / "d")], capsys, "directory")


@pytest.mark.parametrize("where", ["through-a-file", "proc", "missing-dir"])
def test_unusable_output_paths_are_one_line(where, mcap, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = {"through-a-file": mcap / "sub" / "x.json", "proc": Path("/proc/x.json"),
           "missing-dir": tmp_path / "no" / "dir" / "x.json"}[where]
    _refused(["analyze", str(mcap), "--json", str(out)], capsys, str(out))
    assert not out.exists()


def test_a_failing_output_removes_every_output_of_the_run(mcap, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    json_out = tmp_path / "out.json"
    _refused(["analyze", str(mcap), "--json", str(json_out), "--rrd",
              str(tmp_path / "bad" / "dir" / "x.rrd")], capsys, "x.rrd")
    assert not json_out.exists()
    assert not list(tmp_path.glob(".*.tmp"))


def test_two_outputs_naming_one_file_are_refused(mcap, tmp_path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "same"
    _refused(["analyze", str(mcap), "--json", str(out), "--rrd", str(out)], capsys, "also")
    assert not out.exists()


def test_an_error_after_staging_leaves_nothing(tmp_path) -> None:
    target = tmp_path / "x.json"
    target.write_text("old")

    def fail() -> None:
        with Staging() as staged:
            staged.path(target).write_text("new")
            raise RuntimeError

    with pytest.raises(RuntimeError):
        fail()
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]
    with Staging() as staged:
        staged.path(target).write_text("new")
    assert target.read_text() == "new"


def test_check_outputs_skips_stdout_and_none(mcap) -> None:
    check_outputs([mcap], [None, "-"])
    with pytest.raises(OutputError, match="is the input"):
        check_outputs([mcap], ["-", mcap])


def test_a_good_run_writes_both_outputs(mcap, tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-m", "bgrerun.cli.main", "analyze", str(mcap), "--json",
                           str(tmp_path / "a.json"), "--rrd", str(tmp_path / "a.rrd"), "--quiet"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "a.json").stat().st_size > 0
    assert (tmp_path / "a.rrd").stat().st_size > 0
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_batch_never_writes_into_an_input_bag(bagdir, capsys) -> None:  # type: ignore[no-untyped-def]
    before = _digest(bagdir)
    assert main(["batch", str(bagdir), "--out", str(bagdir / "results"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "inside the input directory" in err[0]
    assert _digest(bagdir) == before
    assert not (bagdir / "results").exists()
