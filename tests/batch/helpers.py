"""Helpers of the batch tests: a small fleet of recordings, process-tree inspection, and
a worker function that crashes on purpose (imported by pool workers, so it lives here)."""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

FLEET: tuple[tuple[str, str, str, int], ...] = (
    # (relative path, recipe, layout, seed)
    ("day1/x.mcap", "street", "mcap-ros2", 0),
    ("day1/tripod.bag", "tripod", "ros1bag", 1),
    ("day2/x.mcap", "follow", "mcap-ros1", 2),
    ("day2/stairs_sqlite", "stairs", "ros2bag-sqlite3", 3),
    ("day2/nested/aerial_mcap", "aerial", "ros2bag-mcap", 4),
)
"""Five recordings: two ``x.mcap`` in different directories, a ROS 1 bag, and two ROS 2
bag directories (sqlite3 and MCAP storage), one nested deeper."""


@dataclass(frozen=True)
class Fleet:
    root: Path
    paths: tuple[str, ...]  # absolute, in FLEET order


def write_fleet(root: Path, *, frames: int = 80,
                specs: tuple[tuple[str, str, str, int], ...] = FLEET) -> Fleet:
    """Write the recordings of ``specs`` under ``root``."""
    from bgrerun.synth.generators import make_scene
    from readers.writers import write_recording

    paths = []
    for rel, recipe, layout, seed in specs:
        scene = make_scene(recipe, rng=np.random.default_rng(seed), noise="realistic",
                           frames=frames)
        target = root / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        write_recording(target, scene.recording.segments, layout=layout)
        paths.append(os.path.abspath(target))
    return Fleet(root, tuple(paths))


def copy_fleet(fleet: Fleet, dest: Path) -> Fleet:
    """A copy of ``fleet`` under ``dest`` (for tests that change recordings)."""
    shutil.copytree(fleet.root, dest)
    return Fleet(dest, tuple(os.path.join(dest, os.path.relpath(p, fleet.root))
                             for p in fleet.paths))


def temporaries(directory: Path) -> list[Path]:
    """Hidden ``.*.tmp`` entries anywhere under ``directory``."""
    return [p for p in directory.rglob(".*") if p.name.endswith(".tmp")]


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (Linux ``/proc``)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry.name))
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not count)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def crash_or_process(job: object) -> object:
    """Pool worker function: dies (like a segfault) on recordings named ``crash*``, raises
    on ``raise*``, else does the real work."""
    from bgrerun.batch.jobs import Job, local_process_job

    assert isinstance(job, Job)
    stem = Path(job.path).name
    if stem.startswith("crash"):
        os._exit(70)
    if stem.startswith("raise"):
        msg = "the engine saw this"
        raise RuntimeError(msg)
    return local_process_job(job)


def blas_threads() -> list[int]:
    """Pool worker function: the thread counts of the BLAS libraries loaded here."""
    from threadpoolctl import threadpool_info

    return [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]
