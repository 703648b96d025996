"""Containers: an MCAP file (any profile), a ROS 1 bag, a ROS 2 bag directory (sqlite3 or
MCAP storage), each taking encoded messages channel by channel."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from bgrerun.synth.writers.layouts import LIBRARY
from bgrerun.synth.writers.messages import Encoder, Stream
from bgrerun.synth.writers.ros import RosEncoder

# --------------------------------------------------------------------------------------
# Sinks: containers.


class Sink(Protocol):
    def channel(self, stream: Stream) -> int: ...

    def write(self, channel: int, log_time: int, data: bytes) -> None: ...

    def close(self) -> None: ...

    def abort(self) -> None: ...


class McapSink:
    def __init__(
        self,
        path: Path,
        encoder: Encoder,
        *,
        profile: str,
        compression: str,
        chunk_size: int | None,
        summary: bool,
    ) -> None:
        self.encoder = encoder
        self.file = path.open("xb")
        kinds = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }
        extra: dict[str, Any] = {}
        if not summary:
            extra = {
                "index_types": IndexType.NONE,
                "repeat_channels": False,
                "repeat_schemas": False,
                "use_statistics": False,
                "use_summary_offsets": False,
            }
        self.writer: Any = McapWriter(
            self.file,
            chunk_size=chunk_size if chunk_size is not None else 1024 * 1024,
            compression=kinds[compression],
            **extra,
        )
        self.writer.start(profile=profile, library=LIBRARY)
        self.schemas: dict[str, int] = {}
        self.ros1 = isinstance(encoder, RosEncoder) and encoder.ros1

    def channel(self, stream: Stream) -> int:
        if stream.type_key not in self.schemas:
            s = self.encoder.schema(stream.type_key)
            self.schemas[stream.type_key] = self.writer.register_schema(
                name=s.name, encoding=s.encoding, data=s.data
            )
        metadata: dict[str, str] = {}
        if isinstance(self.encoder, RosEncoder) and self.ros1:
            metadata = {"md5sum": self.encoder.msgdef(stream.type_key)[1], "callerid": "/bgrerun"}
            if stream.latching:
                metadata["latching"] = "1"
        return int(
            self.writer.register_channel(
                topic=stream.topic,
                message_encoding=self.encoder.message_encoding,
                schema_id=self.schemas[stream.type_key],
                metadata=metadata,
            )
        )

    def write(self, channel: int, log_time: int, data: bytes) -> None:
        self.writer.add_message(channel, log_time=log_time, data=data, publish_time=log_time)

    def close(self) -> None:
        self.writer.finish()
        self.file.close()

    def abort(self) -> None:
        self.file.close()


class _RosbagsSink:
    """What rosbags' two writers share: messages by connection, close, abort. Subclasses
    open ``writer`` and add each channel's connection to ``connections``."""

    writer: Any
    connections: list[Any]

    def write(self, channel: int, log_time: int, data: bytes) -> None:
        self.writer.write(self.connections[channel], log_time, data)

    def close(self) -> None:
        self.writer.close()

    def abort(self) -> None:
        self.writer.abort()


class Ros1BagSink(_RosbagsSink):
    def __init__(
        self, path: Path, encoder: RosEncoder, *, compression: str, chunk_size: int | None
    ) -> None:
        self.encoder = encoder
        self.writer = Bag1Writer(path)
        if compression != "none":
            fmt = {"bz2": Bag1Writer.CompressionFormat.BZ2, "lz4": Bag1Writer.CompressionFormat.LZ4}
            self.writer.set_compression(fmt[compression])
        if chunk_size is not None:
            self.writer.chunk_threshold = chunk_size
        self.writer.open()
        self.connections: list[Any] = []

    def channel(self, stream: Stream) -> int:
        text, md5 = self.encoder.msgdef(stream.type_key)
        conn = self.writer.add_connection(
            stream.topic,
            self.encoder.typename(stream.type_key),
            msgdef=text,
            md5sum=md5,
            callerid="/bgrerun",
            latching=1 if stream.latching else None,
        )
        self.connections.append(conn)
        return len(self.connections) - 1


class Ros2BagSink(_RosbagsSink):
    def __init__(
        self, path: Path, encoder: RosEncoder, *, storage: str, compression: str, version: int
    ) -> None:
        self.encoder = encoder
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.writer = Bag2Writer(path, version=version, storage_plugin=plugin)  # type: ignore[arg-type]
        if compression == "zstd":
            mode = CompressionMode.STORAGE if storage == "mcap" else CompressionMode.MESSAGE
            self.writer.set_compression(mode, CompressionFormat.ZSTD)
        self.writer.open()
        self.connections: list[Any] = []

    def channel(self, stream: Stream) -> int:
        qos: list[Any] = []
        if stream.latching:
            qos = [
                Qos(
                    QosHistory.KEEP_LAST,
                    1,
                    QosReliability.RELIABLE,
                    QosDurability.TRANSIENT_LOCAL,
                    QosTime(0, 0),
                    QosTime(0, 0),
                    QosLiveliness.AUTOMATIC,
                    QosTime(0, 0),
                    avoid_ros_namespace_conventions=False,
                )
            ]
        conn = self.writer.add_connection(
            stream.topic,
            self.encoder.typename(stream.type_key),
            typestore=self.encoder.ts,
            offered_qos_profiles=qos,
        )
        self.connections.append(conn)
        return len(self.connections) - 1
