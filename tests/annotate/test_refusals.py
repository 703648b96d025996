"""Refusals and errors: the input is never the output, nothing is left behind on error."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from annotate_helpers import Base, dump, leftovers, tree_state, write_zoo
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bgrerun.annotate.annotation import AnnotateError, annotate, copy_mcap
from bgrerun.cli.commands.annotate import run
from bgrerun.cli.main import main
from readers.errors import ReaderError


def one_error_line(capsys: pytest.CaptureFixture[str], *must: str) -> str:
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err
    assert err.count("\n") == 1, err
    assert err.startswith("bgrerun: error: ")
    for text in must:
        assert text in err, (text, err)
    return err


@pytest.fixture
def src(tmp_path: Path, base: Base) -> Path:
    path = tmp_path / "in.mcap"
    shutil.copyfile(base.mcap, path)
    return path


def listing(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


@pytest.mark.parametrize("force", [False, True])
def test_out_is_in(src: Path, capsys: pytest.CaptureFixture[str], force: bool) -> None:
    before = tree_state(src)
    assert run(path=str(src), out=str(src), force=force) == 2
    one_error_line(capsys, "is the input")
    assert tree_state(src) == before
    assert listing(src.parent) == ["in.mcap"]


@pytest.mark.parametrize("how", ["symlink", "hardlink", "dotdot", "relative"])
def test_out_is_in_through_another_path(src: Path, capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch, how: str) -> None:
    tmp = src.parent
    (tmp / "sub").mkdir()
    if how == "symlink":
        out = tmp / "link.mcap"
        out.symlink_to(src)
    elif how == "hardlink":
        out = tmp / "hard.mcap"
        os.link(src, out)
    elif how == "dotdot":
        out = tmp / "sub" / ".." / "in.mcap"
    else:
        monkeypatch.chdir(tmp / "sub")
        out = Path("..") / "in.mcap"
    before = tree_state(src)
    names = listing(tmp)
    assert run(path=str(src), out=str(out), force=True) == 2
    one_error_line(capsys, "is the input")
    assert tree_state(src) == before
    assert listing(tmp) == names
    assert listing(tmp / "sub") == []


@pytest.mark.parametrize("target", ["dir", "db3", "metadata"])
def test_out_inside_the_bag_directory(tmp_path: Path, base: Base,
                                      capsys: pytest.CaptureFixture[str], target: str) -> None:
    from readers.writers import write_recording

    bag = write_recording(tmp_path / "bagdir", base.segments, layout="ros2bag-sqlite3")
    source = {"dir": bag, "db3": next(bag.glob("*.db3")), "metadata": bag / "metadata.yaml"}
    before = tree_state(bag)
    for out in (bag / "annotated.mcap", bag / "deeper" / "x.mcap", bag):
        assert run(path=str(source[target]), out=str(out), force=True) == 2
        one_error_line(capsys)
    assert tree_state(bag) == before
    assert listing(tmp_path) == ["bagdir"]


def test_existing_out_needs_force(src: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = src.parent / "out.mcap"
    out.write_bytes(b"keep me")
    assert run(path=str(src), out=str(out)) == 2
    one_error_line(capsys, "exists", "--force")
    assert out.read_bytes() == b"keep me"
    assert run(path=str(src), out=str(out), force=True, quiet=True) == 0
    assert capsys.readouterr().err == ""
    assert out.read_bytes().startswith(b"\x89MCAP0\r\n")
    assert listing(src.parent) == ["in.mcap", "out.mcap"]


def test_out_mode_follows_umask(src: Path, base: Base) -> None:
    out = src.parent / "out.mcap"
    old = os.umask(0o022)
    try:
        annotate(src, out, analysis=base.analysis)
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize("problem", ["missing-dir", "is-dir", "missing-input"])
def test_bad_paths(src: Path, capsys: pytest.CaptureFixture[str], problem: str) -> None:
    tmp = src.parent
    path, out = str(src), str(tmp / "nowhere" / "out.mcap")
    if problem == "is-dir":
        (tmp / "adir").mkdir()
        out = str(tmp / "adir")
    elif problem == "missing-input":
        path, out = str(tmp / "absent.mcap"), str(tmp / "out.mcap")
    names = listing(tmp)
    assert run(path=path, out=out) == 2
    one_error_line(capsys)
    assert listing(tmp) == names


@pytest.mark.parametrize("cut", [0.5, 0.98])
def test_truncated_mcap_leaves_nothing(src: Path, capsys: pytest.CaptureFixture[str],
                                       cut: float) -> None:
    data = src.read_bytes()
    bad = src.parent / "truncated.mcap"
    bad.write_bytes(data[: int(len(data) * cut)])
    out = src.parent / "out.mcap"
    assert run(path=str(bad), out=str(out)) == 2
    one_error_line(capsys, str(bad))
    assert not out.exists()
    assert leftovers(src.parent) == []
    assert listing(src.parent) == ["in.mcap", "truncated.mcap"]


@pytest.mark.parametrize("damage", ["truncate", "truncate-footer", "flip-chunk", "garbage"])
def test_copy_layer_errors(tmp_path: Path, damage: str) -> None:
    """The raw copy reports a damaged MCAP as a ReaderError naming the file; no output."""
    zoo = write_zoo(tmp_path / "zoo.mcap")
    data = bytearray(zoo.read_bytes())
    if damage == "truncate":
        data = data[: len(data) // 2]
    elif damage == "truncate-footer":
        data = data[:-5]
    elif damage == "flip-chunk":
        data[len(data) // 2] ^= 0x40
    else:
        data = bytearray(b"\x89MCAP0\r\n" + b"\x07" * 64)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    out = tmp_path / "out.mcap"
    with pytest.raises(ReaderError) as info:
        copy_mcap(bad, out)
    assert str(info.value).startswith(f"{bad}: ")
    assert listing(tmp_path) == ["bad.mcap", "zoo.mcap"]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_failure_midway_keeps_the_old_output(tmp_path: Path,
                                             exc: type[BaseException]) -> None:
    zoo = write_zoo(tmp_path / "zoo.mcap")
    out = tmp_path / "out.mcap"
    out.write_bytes(b"old")

    def boom(*_: object) -> None:
        raise exc

    with pytest.raises(exc):
        copy_mcap(zoo, out, force=True, extra=boom)
    assert out.read_bytes() == b"old"
    assert listing(tmp_path) == ["out.mcap", "zoo.mcap"]


def test_library_refusals_raise_annotate_error(src: Path, base: Base) -> None:
    with pytest.raises(AnnotateError, match="is the input"):
        annotate(src, src, analysis=base.analysis, force=True)
    with pytest.raises(AnnotateError, match="is the input"):
        copy_mcap(src, src, force=True)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mangled_mcap_only_reader_errors(data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        zoo = bytearray(write_zoo(tmp / "zoo.mcap", compression="lz4").read_bytes())
        (tmp / "zoo.mcap").unlink()
        kind = data.draw(st.sampled_from(["truncate", "flip", "overwrite"]))
        if kind == "truncate":
            zoo = zoo[: data.draw(st.integers(0, len(zoo) - 1))]
        else:
            at = data.draw(st.integers(0, len(zoo) - 1))
            if kind == "flip":
                zoo[at] ^= 1 << data.draw(st.integers(0, 7))
            else:
                zoo[at : at + 8] = data.draw(st.binary(min_size=8, max_size=8))
        bad = tmp / "bad.mcap"
        bad.write_bytes(bytes(zoo))
        out = tmp / "out.mcap"
        try:
            copy_mcap(bad, out)
        except ReaderError:
            assert listing(tmp) == ["bad.mcap"]
        else:
            dump(out)  # a copy that succeeded is a valid MCAP
            assert listing(tmp) == ["bad.mcap", "out.mcap"]


def test_help_explains(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["annotate", "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for needle in ("IN", "OUT", "--force", "sidecar", "/bgrerun/analysis", "/bgrerun/evidence",
                   "bgrerun.analysis/1", "JSON Schema", "temporary", "symlink", "bag directory",
                   "Exit status", "--segment", "--tolerance-ms", "library", "compression"):
        assert needle in text, needle
