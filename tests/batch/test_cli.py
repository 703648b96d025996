"""``bgrerun batch``: exit status, error lines, summary on stdout, progress on stderr,
the Ray-less error."""

from __future__ import annotations

import io
import os
import sys
from pathlib import Path

import pytest

from bgrerun.batch.jobs import Outcome
from bgrerun.batch.run import BatchProgress, run_batch
from bgrerun.cli.main import main
from bgrerun.errors import BatchError
from tests.batch.helpers import Fleet


def test_cli_runs_and_prints_the_summary(fleet: Fleet, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "in" / "broken.mcap"
    bad.parent.mkdir()
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 40)
    rc = main(["batch", str(fleet.root / "day1"), str(bad), "--out", str(tmp_path / "out"),
               "--jobs", "2"])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    assert "# bgrerun batch: 3 recordings" in captured.out
    assert "## Failures (1)" in captured.out
    assert "1 recording failed" in captured.out
    assert f"wrote {tmp_path / 'out' / 'index.parquet'}" in captured.out
    assert "batch: 3 recordings, 0 already in the index, 3 to analyse (local, 2 workers)" in (
        captured.err)
    assert "rec/s" in captured.err
    assert (tmp_path / "out" / "summary.md").read_text().startswith("# bgrerun batch")


def test_quiet_prints_nothing(fleet: Fleet, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["batch", fleet.paths[0], "--out", str(tmp_path / "out"), "-j", "1",
               "--quiet"])
    assert rc == 0
    assert capsys.readouterr() == ("", "")


@pytest.mark.parametrize(("args", "message"), [
    (["{empty}"], "no recordings found in"),
    (["{empty}/nope.mcap"], "nope.mcap: no such file or directory"),
    (["{fleet}", "--out", "{file}/sub"], "cannot write there"),
    (["{fleet}", "--out", "{file}"], "exists and is not a directory"),
    (["{fleet}", "--jobs", "0"], "--jobs must be at least 1, not 0"),
    (["{fleet}", "--ray-address", "auto"], "--ray-address needs --engine ray"),
    (["{fleet}", "--mapping", "{empty}/no.toml"], "--mapping"),
])
def test_bad_arguments_exit_2(args: list[str], message: str, fleet: Fleet, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    afile = tmp_path / "afile"
    afile.write_text("x")
    fmt = {"empty": empty, "fleet": fleet.paths[0], "file": afile}
    argv = ["batch", *(a.format(**fmt) for a in args)]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "out")]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("bgrerun: error: ")
    assert err.count("\n") == 1
    assert message in err


def test_a_busy_directory_is_refused(fleet: Fleet, tmp_path: Path) -> None:
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    with (out / ".bgrerun-batch.lock").open("a") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        with pytest.raises(BatchError, match="another bgrerun batch is writing there"):
            run_batch([fleet.paths[0]], out=out, jobs=1)


def test_missing_ray_gives_one_clear_line(fleet: Fleet, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    rc = main(["batch", fleet.paths[0], "--out", str(tmp_path / "out"), "--engine", "ray"])
    assert rc == 2
    assert capsys.readouterr().err == (
        "bgrerun: error: --engine ray needs Ray: pip install 'bgrerun[ray]'\n")
    assert not (tmp_path / "out").exists()


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _outcome(fleet: Fleet, error: str | None = None) -> Outcome:
    from bgrerun.batch.index import IndexRow

    return Outcome(IndexRow(path=fleet.paths[0], name="n", container="mcap",
                            options_sha256="0", bgrerun_version="0", error=error))


def test_progress_plain_lines_off_a_terminal(fleet: Fleet) -> None:
    stream = io.StringIO()
    meter = BatchProgress(3, stream=stream, interval=0.0)
    meter.result(_outcome(fleet))
    meter.result(_outcome(fleet, "bad"))
    meter.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 3
    assert lines[0].startswith("batch: 1/3 done  ")
    assert "rec/s" in lines[0]
    assert "ETA " in lines[0]
    assert lines[1].startswith("batch: 2/3 done, 1 failed")
    assert "\r" not in stream.getvalue()


def test_progress_live_line_on_a_terminal(fleet: Fleet, monkeypatch: pytest.MonkeyPatch) -> None:
    stream = _Tty()
    meter = BatchProgress(2, stream=stream)
    clock = [0.0]
    monkeypatch.setattr("bgrerun.batch.run.time.monotonic", lambda: clock[0])
    meter = BatchProgress(2, stream=stream)
    clock[0] = 1.0
    meter.result(_outcome(fleet))
    text = stream.getvalue()
    assert text.startswith("\rbatch: 1/2 done  1.00 rec/s  ETA 0:01")
    assert text.endswith("\x1b[K")
    meter.close()
    assert stream.getvalue().endswith("\r\x1b[K")
    assert "\n" not in stream.getvalue()


def test_summary_lists_undecided_low_confidence_and_failures(tmp_path: Path) -> None:
    from bgrerun.batch.index import IndexRow
    from bgrerun.batch.run import summary_markdown

    def row(name: str, **kw: object) -> IndexRow:
        return IndexRow(path=os.path.join("/data", name), name=name, container="mcap",
                        options_sha256="0", bgrerun_version="0", **kw)  # type: ignore[arg-type]

    rows = [
        row("a.mcap", background="bg", decided=True, pick="bg", confidence=0.95),
        row("b.mcap", background="bg", decided=True, pick="bg", confidence=0.65),
        row("c.mcap", background=None, decided=False, pick="car", confidence=0.41),
        row("d.mcap", error="d.mcap: truncated | corrupt", error_type="ReaderError"),
        *(row(f"u{i}.mcap", decided=False, pick="x", confidence=0.3) for i in range(4)),
    ]
    text = summary_markdown(rows, out=tmp_path, total=9, analysed=8, skipped=0,
                            interrupted=True, limit=2)
    assert "# bgrerun batch: 9 recordings" in text
    assert "**interrupted**: 1 not done yet" in text
    assert "| bg | 2 |" in text
    assert "| (undecided) | 5 |" in text
    assert "## Undecided (5)" in text
    assert "| c.mcap | car | 0.41 |" in text
    assert "... and 3 more" in text
    assert "## Low confidence (< 0.7) (1)" in text
    assert "| b.mcap | bg | 0.65 |" in text
    assert "a.mcap" not in text
    assert "## Failures (1)" in text
    assert "truncated \\| corrupt" in text
