"""Runtime dependencies are what the runtime imports: every package of
``[project] dependencies`` is imported by some module of ``bgrerun/`` or ``readers/``
(test-only libraries belong in the ``dev`` extra)."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: Distribution name -> the module it installs, where the two differ.
MODULE = {"rerun-sdk": "rerun", "protobuf": "google.protobuf", "mcap-ros1-support": "mcap_ros1",
          "foxglove-schemas-protobuf": "foxglove_schemas_protobuf", "ruamel.yaml": "ruamel"}


def test_every_runtime_dependency_is_imported_by_the_runtime() -> None:
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    source = "\n".join(p.read_text() for pkg in ("bgrerun", "readers")
                       for p in (ROOT / pkg).rglob("*.py"))
    unused = []
    for dep in deps:
        name = re.split(r"[<>=!~\[ ;]", dep, maxsplit=1)[0]
        module = re.escape(MODULE.get(name, name.replace("-", "_")))
        if not re.search(rf"^\s*(from|import) {module}\b", source, flags=re.M):
            unused.append(name)
    assert unused == []


def test_the_demo_extra_is_imported_by_the_writers_only() -> None:
    """rosbags and foxglove-schemas-protobuf (the ``demo`` extra) are not runtime
    dependencies: only the recording writers (``bgrerun/synth/writers``) import them."""
    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]["demo"]
    modules = [MODULE.get(n, n.replace("-", "_"))
               for n in (re.split(r"[<>=!~\[ ;]", d, maxsplit=1)[0] for d in extra)]
    assert sorted(modules) == ["foxglove_schemas_protobuf", "rosbags"]
    writers = ROOT / "bgrerun" / "synth" / "writers"
    users = sorted(
        str(p.relative_to(ROOT)) for pkg in ("bgrerun", "readers")
        for p in (ROOT / pkg).rglob("*.py")
        if not p.is_relative_to(writers) and any(
            re.search(rf"^\s*(from|import) {re.escape(m)}\b", p.read_text(), flags=re.M)
            for m in modules))
    assert users == []
