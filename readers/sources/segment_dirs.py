"""Which directories and files are segment-file inputs: a COLMAP model directory, a
directory of models, trajectory files (sniffed by their first bytes). What the sniffer
(:mod:`readers.containers`) asks about a directory; reading them is
:mod:`readers.sources.segment_files`'s."""

from __future__ import annotations

from pathlib import Path

from readers.errors import ReaderError
from readers.sources import colmap, trajectory

__all__ = ["TIMESTAMPS_FILE", "colmap_model_dir", "colmap_segment_dirs", "sniff_trajectory",
           "trajectory_files"]

TIMESTAMPS_FILE = "timestamps.txt"


def colmap_model_dir(directory: Path) -> Path | None:
    """Where the model of a segment directory is: itself, or ``sparse/0``, or ``sparse``."""
    for cand in (directory, directory / "sparse" / "0", directory / "sparse"):
        if cand.is_dir() and colmap.model_files(cand) is not None:
            return cand
    return None


def colmap_segment_dirs(directory: Path) -> list[Path]:
    """Sub-directories of ``directory`` that hold a model (sorted by name)."""
    try:
        subs = sorted(p for p in directory.iterdir() if p.is_dir() and
                      not p.name.startswith("."))
    except OSError as err:
        raise ReaderError(directory, f"cannot list directory: {err.strerror or err}") from err
    return [p for p in subs if colmap_model_dir(p) is not None]


def trajectory_files(directory: Path) -> list[Path]:
    """Files directly in ``directory`` sniffed as trajectories (sorted by name)."""
    out = []
    try:
        entries = sorted(directory.iterdir())
    except OSError as err:
        raise ReaderError(directory, f"cannot list directory: {err.strerror or err}") from err
    for p in entries:
        if p.name.startswith(".") or p.suffix.lower() in trajectory.POINTS_SUFFIXES:
            continue
        if p.name == TIMESTAMPS_FILE or p.name.endswith(("_times.txt", ".times")) or \
                p.name == "times.txt":
            continue
        if p.is_file() and sniff_trajectory(p) is not None:
            out.append(p)
    return out


def sniff_trajectory(path: Path) -> str | None:
    """The trajectory format of a file, or ``None``."""
    try:
        with path.open("rb") as f:
            head = f.read(trajectory.SNIFF_BYTES)
    except OSError:
        return None
    return trajectory.sniff_text(head)
