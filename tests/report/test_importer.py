"""``rerun-importer-bgrerun``: header sniffing and exit 66, and end to end through the real
viewer (``rerun FILE --save out.rrd`` with the importer first on ``PATH``)."""

from __future__ import annotations

import os
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bgrerun.cli import importer
from bgrerun.report.paths import Paths
from bgrerun.synth.generators import make_scene
from readers.writers import write_recording

from .conftest import REPO, RERUN, rrd_summary

RRD_MAGIC = b"RRF2"


@pytest.fixture(scope="module")
def scene() -> Any:
    return make_scene("street", rng=np.random.default_rng(5), noise="realistic", frames=150)


@pytest.fixture(scope="module")
def bags(scene: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bags")
    segs = scene.recording.segments
    return {
        "ros1": write_recording(d / "street.bag", segs, layout="ros1bag"),
        "ros2": write_recording(d / "street_ros2", segs, layout="ros2bag-sqlite3"),
        "mcap": write_recording(d / "street.mcap", segs, layout="mcap-ros2"),
        "single": write_recording(d / "single.bag", segs[:1], layout="ros1bag"),
    }


@pytest.fixture(scope="module")
def shim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory holding an executable ``rerun-importer-bgrerun`` that runs this worktree's
    importer (the shared editable install is left alone)."""
    d = tmp_path_factory.mktemp("shim")
    exe = d / "rerun-importer-bgrerun"
    exe.write_text(f'#!/bin/sh\nPYTHONPATH="{REPO}" exec "{sys.executable}" '
                   '-m bgrerun.cli.importer "$@"\n')
    exe.chmod(0o755)
    return d


def _viewer_save(shim: Path, target: Path, out: Path) -> subprocess.CompletedProcess[str]:
    # only the shim and the system on PATH: no other importer of the same name is found
    env = {**os.environ, "PATH": f"{shim}:/usr/bin:/bin"}
    # its own port: other viewers on this machine may hold the default one
    return subprocess.run([str(RERUN), str(target), "--port", "auto", "--save", str(out)], env=env,
                          capture_output=True, text=True, timeout=180, check=False)


def _run_importer(*args: str) -> subprocess.CompletedProcess[bytes]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "bgrerun.cli.importer", *args], env=env,
                          capture_output=True, timeout=180, check=False)


# ------------------------------------------------------------------ not ours: 66 at once


class _Counting:
    """Records how many bytes the importer reads from the file it sniffs."""

    def __init__(self, f: Any, log: list[int]) -> None:
        self.f, self.log = f, log

    def read(self, n: int = -1) -> bytes:
        data: bytes = self.f.read(n)
        self.log.append(len(data))
        return data

    def __enter__(self) -> _Counting:
        return self

    def __exit__(self, *exc: object) -> None:
        self.f.close()


@pytest.mark.parametrize("kind", ["text", "mcap", "empty_dir", "missing"])
def test_not_a_bag_is_66_from_the_header(kind: str, bags: dict[str, Path], tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    if kind == "text":
        target = tmp_path / "notes.bag"  # the extension does not matter, the bytes do
        target.write_text("hello\n" * 100_000)
    elif kind == "mcap":
        target = bags["mcap"]
    elif kind == "empty_dir":
        target = tmp_path / "dir"
        target.mkdir()
    else:
        target = tmp_path / "nothing.bag"
    reads: list[int] = []
    real_open = Path.open

    def counting_open(self: Path, *a: Any, **k: Any) -> Any:
        return _Counting(real_open(self, *a, **k), reads)

    monkeypatch.setattr(Path, "open", counting_open)
    assert importer.main([str(target), "--recording-id", "r", "--unknown", "x"]) == 66
    assert sum(reads) <= 16


def test_66_imports_nothing_heavy(tmp_path: Path) -> None:
    """Exit 66 comes back before any heavy import (what makes it quick; the time itself is
    a benchmark's business)."""
    target = tmp_path / "notes.txt"
    target.write_text("not a bag")
    heavy = ("rerun", "numpy", "scipy", "mcap", "apsw", "rosbags", "zstandard", "lz4",
             "ruamel", "google", "readers.api", "readers.sources", "bgrerun.api")
    code = ("import sys; from bgrerun.cli.importer import main; "
            f"rc = main([{str(target)!r}]); "
            f"print(rc, sorted(m for m in sys.modules if m.startswith({heavy!r})))")
    res = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(REPO)},
                         capture_output=True, text=True, timeout=60, check=True)
    assert res.stdout.strip() == "66 []"


def test_sniff(bags: dict[str, Path], tmp_path: Path) -> None:
    """The importer takes exactly the bags, as the readers' one sniffer names them."""
    from readers import sniff

    text = tmp_path / "notes.bag"
    text.write_text("1 0 0 0 0 0 0 1\n")  # a TUM line: a trajectory, not a bag
    truncated = tmp_path / "short.bag"
    truncated.write_bytes(bags["ros1"].read_bytes()[:8])
    db3 = next(bags["ros2"].glob("*.db3"))
    (tmp_path / "empty").mkdir()
    cases = {
        bags["ros1"]: ("ros1bag", True), bags["ros2"]: ("ros2bag", True),
        bags["ros2"] / "metadata.yaml": ("ros2bag", True), db3: ("ros2bag", True),
        bags["mcap"]: ("mcap", False), text: ("trajectory", False),
        truncated: ("unknown", False), tmp_path / "missing.bag": ("unknown", False),
        tmp_path / "empty": ("unknown", False), tmp_path: ("trajectory", False),
    }
    for path, (container, ours) in cases.items():
        assert sniff(path) == container, path
        assert importer.ours(path) is ours, path


def test_bag_without_segments_is_66_quietly(bags: dict[str, Path]) -> None:
    res = _run_importer(str(bags["single"]), "--recording-id", uuid.uuid4().hex)
    assert res.returncode == 66
    assert res.stdout == b""
    assert len(res.stderr.decode().strip().splitlines()) == 1


def test_damaged_bag_is_one_error_line(bags: dict[str, Path], tmp_path: Path) -> None:
    data = bags["ros1"].read_bytes()
    broken = tmp_path / "broken.bag"
    broken.write_bytes(data[: len(data) // 3])
    res = _run_importer(str(broken))
    assert res.returncode == 2
    assert res.stdout == b""
    lines = res.stderr.decode().strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("bgrerun: error:")


# ------------------------------------------------------------------ ours: RRD on stdout


def test_stdout_is_only_rrd(bags: dict[str, Path], tmp_path: Path) -> None:
    res = _run_importer(str(bags["ros1"]), "--application-id", "app", "--recording-id", "rid",
                        "--entity-path-prefix", "/outer", "--time_sequence", "sim=42",
                        "--time_duration_nanos", "log_time=5", "--sequence", "sim=7",
                        "--some-future-flag", "--static")
    assert res.returncode == 0, res.stderr.decode()
    assert res.stdout.startswith(RRD_MAGIC)
    out = tmp_path / "stdout.rrd"
    out.write_bytes(res.stdout)
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(out)], capture_output=True,
                            timeout=120, check=False)
    assert verify.returncode == 0, verify.stderr
    from rerun.chunk import RrdReader

    rec = RrdReader(out).recordings()
    assert [(r.application_id, r.recording_id) for r in rec] == [("app", "rid")]
    s = rrd_summary(out)
    paths = Paths("outer/bgrerun")
    assert paths.summary in s
    assert all(e.startswith(("/outer/bgrerun/", "/__properties")) for e in s)
    cam = next(v for e, v in s.items() if e.endswith("/world/camera"))
    assert cam.timelines == {"frame", "time", "sim"}  # sim from --time_sequence, log_time skipped


def test_ros1_bag_through_the_viewer(bags: dict[str, Path], shim: Path, tmp_path: Path) -> None:
    out = tmp_path / "bag.rrd"
    res = _viewer_save(shim, bags["ros1"], out)
    assert res.returncode == 0, res.stderr[-2000:]
    s = rrd_summary(out)
    paths = Paths("bgrerun")
    assert paths.summary in s
    hyps = {e.split("/")[3] for e in s if e.startswith("/bgrerun/hypotheses/")}
    assert len(hyps) >= 2
    for h in hyps:
        assert paths.camera(h) in s
    from rerun.chunk import RrdReader

    assert len(RrdReader(out).blueprints()) >= 1


def test_ros2_bag_dir_through_the_viewer_once(bags: dict[str, Path], shim: Path,
                                              tmp_path: Path, scene: Any) -> None:
    """The viewer runs importers on the directory and on each file in it; the analysis must
    appear once."""
    out = tmp_path / "dir.rrd"
    res = _viewer_save(shim, bags["ros2"], out)
    assert res.returncode == 0, res.stderr[-2000:]
    s = rrd_summary(out)
    paths = Paths("bgrerun")
    assert paths.summary in s
    assert s[paths.summary].rows["TextDocument:text"] == 1
    cams = [e for e in s if e.startswith("/bgrerun/hypotheses/") and e.endswith("/world/camera")]
    assert cams
    for e in cams:
        h = e.split("/")[3]
        seg = next(x for x in scene.recording.segments if x.name == h)
        # at most one pose per recorded sample of h: not analysed three times over
        assert s[e].rows["Transform3D:translation"] <= seg.frames


def test_bag_with_a_video_opens_on_the_camera_view(scene: Any, tmp_path: Path) -> None:
    """The viewer plugin on a ROS 1 bag that carries images: the camera view's entities
    under the plugin's prefix, and a blueprint whose first view is that camera view."""
    import rerun.blueprint as rrb

    from bgrerun import analyze
    from bgrerun.report import report_blueprint
    from bgrerun.synth.video import scene_video

    bag = write_recording(tmp_path / "video.bag", scene.recording.segments, layout="ros1bag",
                          video=scene_video(scene))
    res = _run_importer(str(bag), "--application-id", "app", "--recording-id", "rid")
    assert res.returncode == 0, res.stderr[-2000:]
    out = tmp_path / "plugin.rrd"
    out.write_bytes(res.stdout)
    s = rrd_summary(out)
    images = [e for e in s if e.startswith("/bgrerun/hypotheses/") and e.endswith(
        "/world/camera/image")]
    assert len(images) == 1
    assert s[images[0]].rows["EncodedImage:blob"] == scene.camera.stamps_ns.shape[0]
    analysis = analyze(bag)
    node: Any = report_blueprint(analysis, prefix="bgrerun").root_container
    while not isinstance(node, rrb.View):
        node = next(iter(node.contents))
    assert isinstance(node, rrb.Spatial2DView)
    assert str(images[0]).startswith("/bgrerun/")


# ------------------------------------------------------------------ streaming


def _chunk_order(rrd: Path) -> list[str]:
    """Entity path of every recording chunk, in the order the stream holds them."""
    from rerun.chunk import RrdReader

    return [chunk.entity_path for chunk in RrdReader(rrd).stream()]


def _verify(rrd: Path) -> None:
    res = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True,
                         timeout=120, check=False)
    assert res.returncode == 0, res.stderr[-2000:]


def _trajectories_then_analysis(rrd: Path, scene: Any, prefix: str = "/bgrerun") -> None:
    order = _chunk_order(rrd)
    traj = [i for i, e in enumerate(order) if e.startswith(f"{prefix}/trajectories/")]
    rest = [i for i, e in enumerate(order)
            if e.startswith(f"{prefix}/") and not e.startswith(f"{prefix}/trajectories/")]
    assert traj, order[:20]
    assert rest, order[:20]
    # the first part of the stream holds every raw trajectory, the analysis only follows
    assert max(traj) < min(rest), (order[: max(traj) + 2])
    s = rrd_summary(rrd)
    for seg in scene.recording.segments:
        cam = s[f"{importer.trajectory_path(prefix, seg.name)}/camera"]
        assert cam.rows["Transform3D:translation"] == seg.frames  # every pose as read
        assert cam.timelines == {"frame", "time"}
        assert s[f"{importer.trajectory_path(prefix, seg.name)}/path"].static


def test_stream_holds_the_trajectories_before_the_analysis(bags: dict[str, Path],
                                                           scene: Any, tmp_path: Path) -> None:
    """Through a pipe (what the viewer gives the importer), the stream is written as it goes:
    the raw trajectories first, the analysis after; the whole stream is one valid RRD."""
    res = _run_importer(str(bags["ros1"]), "--recording-id", "rid")
    assert res.returncode == 0, res.stderr[-2000:]
    out = tmp_path / "piped.rrd"
    out.write_bytes(res.stdout)
    _verify(out)
    _trajectories_then_analysis(out, scene)
    from rerun.chunk import RrdReader

    assert [r.recording_id for r in RrdReader(out).recordings()] == ["rid"]
    assert len(RrdReader(out).blueprints()) >= 1
    assert Paths("bgrerun").summary in rrd_summary(out)


def test_stream_to_a_socket_is_buffered_and_whole(bags: dict[str, Path], scene: Any,
                                                  tmp_path: Path) -> None:
    """A stdout Rerun cannot open by name (a socket) gets the same stream, written at the
    end in one piece."""
    import socket

    ours, theirs = socket.socketpair()
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with ours, theirs:
        proc = subprocess.Popen([sys.executable, "-m", "bgrerun.cli.importer", str(bags["ros1"])],
                                stdout=theirs.fileno(), stderr=subprocess.PIPE, env=env)
        theirs.close()
        data = bytearray()
        while chunk := ours.recv(1 << 16):
            data += chunk
        _err = proc.communicate(timeout=180)[1]
    assert proc.returncode == 0, _err[-2000:]
    out = tmp_path / "socket.rrd"
    out.write_bytes(bytes(data))
    _verify(out)
    _trajectories_then_analysis(out, scene)


def test_streamable_descriptors(tmp_path: Path) -> None:
    r, w = os.pipe()
    full = tmp_path / "full.rrd"
    full.write_bytes(b"something")
    empty = tmp_path / "empty.rrd"
    empty.touch()
    try:
        assert importer.streamable(w) == f"/proc/self/fd/{w}"
        with full.open("ab") as f:
            assert importer.streamable(f.fileno()) is None  # opening it by name truncates
        with empty.open("wb") as f:
            assert importer.streamable(f.fileno()) == f"/proc/self/fd/{f.fileno()}"
        assert not importer.reader_gone(w)
        os.close(r)
        r = -1
        assert importer.reader_gone(w)
    finally:
        os.close(w)
        if r >= 0:
            os.close(r)


def test_min_frames_is_the_scorers() -> None:
    from bgrerun.core.scorer import ScoreOptions

    assert ScoreOptions().min_common_frames == importer.MIN_FRAMES


def test_refused_after_the_trajectories_went_out(scene: Any, tmp_path: Path) -> None:
    """Two segments of enough frames whose stamps never meet: the trajectories are streamed,
    then the scorer refuses (too few common frames); the stream ends with a summary that
    says why, exit 0, one stderr line."""
    import dataclasses

    segs = list(scene.recording.segments)
    period = int(np.median(np.diff(segs[0].stamps_ns)))
    apart = [dataclasses.replace(s, stamps_ns=s.stamps_ns + i * period // len(segs))
             for i, s in enumerate(segs)]
    bag = write_recording(tmp_path / "apart.bag", apart, layout="ros1bag")
    res = _run_importer(str(bag))
    assert res.returncode == 0, res.stderr[-2000:]
    lines = res.stderr.decode().strip().splitlines()
    assert len(lines) == 1, lines
    assert "too few common frames" in lines[0], lines
    out = tmp_path / "apart.rrd"
    out.write_bytes(res.stdout)
    _verify(out)
    s = rrd_summary(out)
    assert Paths("bgrerun").summary in s
    assert not [e for e in s if e.startswith("/bgrerun/hypotheses/")]
    for seg in apart:
        assert f"{importer.trajectory_path('bgrerun', seg.name)}/camera" in s
