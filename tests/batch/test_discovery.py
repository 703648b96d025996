"""Expansion of INPUTS: files, directories (recursive, ROS 2 bag directories whole),
glob patterns, the batch directory left out, duplicates dropped."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from bgrerun.batch.run import find_recordings
from bgrerun.errors import BatchError


def _touch(root: Path, *names: str) -> None:
    for name in names:
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"")


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    _touch(tmp_path, "a/one.mcap", "a/two.bag", "a/notes.txt", "a/.hidden.mcap",
           "a/deep/er/three.MCAP",
           "bag2/metadata.yaml", "bag2/bag2_0.db3", "bag2/sub/ignored.mcap",
           "a/mbag/metadata.yaml", "a/mbag/mbag_0.mcap",
           ".cache/four.mcap", "bare.db3")
    return tmp_path


def rel(root: Path, found: list[str]) -> list[str]:
    return [os.path.relpath(p, root) for p in found]


def test_directory_search_takes_bag_directories_whole(tree: Path) -> None:
    found = find_recordings([tree])
    assert rel(tree, found) == [
        "a/one.mcap", "a/two.bag", "a/deep/er/three.MCAP", "a/mbag", "bag2",
    ]
    assert all(os.path.isabs(p) for p in found)
    # Neither a bag's own .db3/.mcap, nor hidden entries, nor other files.
    assert not any(p.endswith(("bag2_0.db3", "mbag_0.mcap", "ignored.mcap", "notes.txt",
                               ".hidden.mcap", "four.mcap", "bare.db3")) for p in found)


def test_order_is_stable_and_sorted_within_a_directory(tree: Path) -> None:
    assert find_recordings([tree]) == find_recordings([tree])
    found = rel(tree, find_recordings([tree / "a"]))
    assert found.index("a/one.mcap") < found.index("a/two.bag")


def test_explicit_files_and_bag_directories(tree: Path) -> None:
    found = find_recordings([tree / "bare.db3", tree / "bag2", tree / "a/notes.txt"])
    assert rel(tree, found) == ["bare.db3", "bag2", "a/notes.txt"]


def test_globs_are_expanded_here(tree: Path) -> None:
    assert rel(tree, find_recordings([str(tree / "a/*.mcap")])) == ["a/one.mcap"]
    assert sorted(rel(tree, find_recordings([str(tree / "**/*.mcap")]))) == sorted(
        ["a/one.mcap", "a/mbag", "bag2"])  # files inside a bag stand for the bag
    # A glob matching a bag directory's contents gives the directory once; other files out.
    assert rel(tree, find_recordings([str(tree / "bag2/*")])) == ["bag2"]
    assert rel(tree, find_recordings([str(tree / "a/*")])) == [
        "a/deep/er/three.MCAP", "a/mbag", "a/one.mcap", "a/two.bag"]
    assert find_recordings([str(tree / "nothing*.mcap")]) == []


def test_duplicates_and_symlinks_are_dropped(tree: Path) -> None:
    (tree / "link.mcap").symlink_to(tree / "a/one.mcap")
    found = find_recordings([tree / "a/one.mcap", tree / "link.mcap", tree / "a",
                             str(tree / "a/*.mcap")])
    assert rel(tree, found).count("a/one.mcap") == 1
    assert "link.mcap" not in rel(tree, found)


def test_the_batch_directory_is_left_out(tree: Path) -> None:
    out = tree / "a" / "batch-out"
    _touch(out, "recordings/x.annotated.mcap")
    found = find_recordings([tree / "a"], exclude=out)
    assert not any("batch-out" in p for p in found)
    assert "a/one.mcap" in rel(tree, found)


def test_a_missing_path_is_an_error(tree: Path) -> None:
    with pytest.raises(BatchError, match=r"nope\.mcap: no such file or directory"):
        find_recordings([tree / "a", tree / "nope.mcap"])
