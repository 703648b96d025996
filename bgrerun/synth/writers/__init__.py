"""Writers: a set of segments into every recording layout the readers must ingest.

Used by the tests, the benchmarks and the demo to produce recordings with a known content
(``docs/input-layout.md``); they need the ``demo`` extra (``pip install 'bgrerun[demo]'``:
rosbags, foxglove-schemas-protobuf), except :mod:`~bgrerun.synth.writers.files`.
:func:`write_recording` writes the :class:`~readers.records.SegmentTrack` records given to
it into

==================== =================================================================
layout               container
==================== =================================================================
``mcap-ros2``        MCAP, ``ros2`` profile, CDR payloads, ``ros2msg`` schemas
``mcap-ros1``        MCAP, ``ros1`` profile, ROS 1 payloads, ``ros1msg`` schemas
``mcap-json``        MCAP, JSON payloads, ``jsonschema`` schemas named ``foxglove.*``
``mcap-protobuf``    MCAP, protobuf payloads, ``protobuf`` (FileDescriptorSet) schemas
``ros1bag``          ROS 1 bag (``rosbags.rosbag1.Writer``)
``ros2bag-sqlite3``  ROS 2 bag directory, sqlite3 storage, ``metadata.yaml``
``ros2bag-mcap``     ROS 2 bag directory, MCAP storage, ``metadata.yaml``
==================== =================================================================

Message definitions come from the rosbags typestores (ROS 2 Humble, ROS 1 Noetic plus
``tf2_msgs/TFMessage``), so the schemas carry the concatenated ``.msg`` text that ROS tools
write, and third-party readers (rosbags, ``mcap_ros1``, ``mcap_ros2``, Rerun) decode them.

By concern:

- :mod:`.layouts`: layouts, message types, compressions, option checks (no library);
- :mod:`.messages`: neutral messages, streams, cloud packing (numpy);
- :mod:`.ros` / :mod:`.foxglove`: encoders (rosbags; protobuf and foxglove schemas);
- :mod:`.sinks`: containers (mcap, rosbags); :mod:`.images`: :class:`Video`;
- :mod:`.recording`: :func:`write_recording`;
- :mod:`.files`: segment files (COLMAP models, trajectories, point files; no extra needed).

The names below are imported on first use, so ``import bgrerun.synth.writers.files`` or
``layouts`` loads no container library.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from bgrerun.synth.writers.images import Video
    from bgrerun.synth.writers.layouts import (
        CLOUD_LAYOUTS,
        COMPRESSIONS,
        FOXGLOVE_LAYOUTS,
        FOXGLOVE_POINTS_TYPES,
        FOXGLOVE_POSE_TYPES,
        LAYOUTS,
        POINTS_TYPES,
        POSE_TYPES,
        ROS_LAYOUTS,
        ROS_POINTS_TYPES,
        ROS_POSE_TYPES,
        combinations,
    )
    from bgrerun.synth.writers.recording import write_recording

__all__ = [
    "CLOUD_LAYOUTS",
    "COMPRESSIONS",
    "FOXGLOVE_LAYOUTS",
    "FOXGLOVE_POINTS_TYPES",
    "FOXGLOVE_POSE_TYPES",
    "LAYOUTS",
    "POINTS_TYPES",
    "POSE_TYPES",
    "ROS_LAYOUTS",
    "ROS_POINTS_TYPES",
    "ROS_POSE_TYPES",
    "Video",
    "combinations",
    "write_recording",
]

#: The top-level modules of the ``demo`` extra (rosbags, foxglove-schemas-protobuf).
EXTRA_MODULES = ("rosbags", "foxglove_schemas_protobuf")

_WHERE = dict.fromkeys(__all__, "layouts")
_WHERE.update({"Video": "images", "write_recording": "recording"})


def __getattr__(name: str) -> Any:
    where = _WHERE.get(name)
    if where is None:
        msg = f"module {__name__!r} has no attribute {name!r}"
        raise AttributeError(msg)
    try:
        module = importlib.import_module(f"{__name__}.{where}")
    except ModuleNotFoundError as err:
        if err.name is None or err.name.split(".")[0] not in EXTRA_MODULES:
            raise
        from bgrerun.errors import MissingExtra

        raise MissingExtra("demo", err.name) from err
    return getattr(module, name)
