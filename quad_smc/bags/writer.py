"""rosbag2 bags written with `rosbags`: what the recorder receives, in MCAP (default) or sqlite3.

Bags are real rosbag2 bags with the Jazzy message definitions, so `ros2 bag`, Foxglove and PlotJuggler
open them; an error closes the bag and says so, so a bag is never left unreadable.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from quad_sim.config import ConfigError

STORAGES = ("mcap", "sqlite3")


def typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


RECEIVE_CLOCK_KEY = "quad_smc.receive_clock"
# Bounded chunks close rosbags' pending MCAP chunk early (McapWriter.close_chunk, not public API): only on the
# rosbags versions that were tested with it; others keep rosbags' own chunks of 1 MiB.
CHUNKING_ROSBAGS = ("0.11.",)


def _chunk_control(writer):
    """rosbags' MCAP storage, if the bounded chunks may reach into it; else (None, why not)."""
    from importlib.metadata import version
    found = version("rosbags")
    storage = getattr(writer, "storage", None)
    if not found.startswith(CHUNKING_ROSBAGS) or not all(hasattr(storage, a) for a in ("close_chunk", "chunk", "bio")):
        return None, (f"bounded chunks need rosbags {' or '.join(v + 'x' for v in CHUNKING_ROSBAGS)} (found {found}): "
                      "rosbags' own chunks of 1 MiB, so a recorder that dies loses up to the last MiB")
    return storage, ""


class BagWriter:
    """A rosbag2 writer that never leaves a bag unreadable: errors close it and say so."""

    def __init__(self, path: str | Path, storage: str = "mcap", receive_clock: str = "system",
                 chunk_duration: float = 0.5, chunk_size: int = 2**20):
        """``receive_clock``: the clock of the receive times written, "system" or "simulated" (a
        recorder on use_sim_time); kept in the bag's custom metadata for :func:`read_flight`.

        MCAP: a chunk is written out (and synced to the disk) once it spans ``chunk_duration`` of bag
        time, holds ``chunk_size`` bytes, or has waited ``chunk_duration`` of wall time: a recorder that
        dies loses at most that chunk (``quad-smc bag recover`` reads the rest). 0: rosbags' own chunks."""
        from rosbags.rosbag2 import StoragePlugin, Writer
        if storage not in STORAGES:
            raise ConfigError(f"storage '{storage}': expected one of {', '.join(STORAGES)}")
        self.path = Path(path)
        if self.path.exists():
            raise ConfigError(f"{self.path}: already exists (rosbag2 writes a new folder)")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"{self.path.parent}: cannot create: {exc.strerror}") from None
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.writer = Writer(self.path, version=9, storage_plugin=plugin)
        self.writer.set_custom_data(RECEIVE_CLOCK_KEY, receive_clock)
        self.store = typestore()
        try:
            self.writer.open()
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot write: {exc.strerror}") from None
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.error = ""
        self.chunk_duration, self.chunk_size = chunk_duration, chunk_size
        self._mcap, self.chunking = (None, "off") if storage != "mcap" or chunk_duration <= 0 else \
            _chunk_control(self.writer)
        self._pending_since: float | None = None      # wall time the pending chunk got its first message

    def add(self, topic: str, msgtype: str, qos_profiles=()) -> None:
        if msgtype not in self.store.types:
            raise ConfigError(f"topic {topic}: type {msgtype} is not in the Jazzy type store")
        self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.store,
                                                             offered_qos_profiles=list(qos_profiles))
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> bool:
        if self.error:
            return False
        try:
            self.writer.write(self.connections[topic], int(timestamp_ns), data)
            if self._mcap is not None:
                self.bound_chunk(int(timestamp_ns))
        except OSError as exc:
            self.error = f"{self.path}: write failed ({exc.strerror}); bag closed with what was written"
            self.close()
            return False
        self.counts[topic] += 1
        return True

    def bound_chunk(self, timestamp_ns: int | None = None) -> None:
        """Write the pending chunk out when it is due (size, bag-time span, or wall-time age); call it on
        every message and now and then without one."""
        store = self._mcap
        if store is None or self.writer is None or not store.chunk.bio.tell():
            return
        now = time.monotonic()
        if self._pending_since is None:
            self._pending_since = now
        span = (timestamp_ns - store.chunk.message_start_time) / 1e9 if timestamp_ns is not None else 0.0
        if (store.chunk.bio.tell() >= self.chunk_size or span >= self.chunk_duration
                or now - self._pending_since >= self.chunk_duration):
            store.close_chunk()
            store.bio.flush()
            os.fsync(store.bio.fileno())
            self._pending_since = None

    def close(self) -> None:
        if self.writer is not None:
            try:
                self.writer.close()
            except OSError as exc:
                self.error = self.error or f"{self.path}: closing failed ({exc.strerror})"
            self.writer = None


def rclpy_qos_to_rosbags(profile):
    """An rclpy QoSProfile as rosbags' Qos, for the bag's offered_qos_profiles metadata."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def dur(d):
        return QosTime(sec=int(d.nanoseconds // 10**9), nsec=int(d.nanoseconds % 10**9))
    return Qos(history=QosHistory(int(profile.history)), depth=int(profile.depth),
               reliability=QosReliability(int(profile.reliability)), durability=QosDurability(int(profile.durability)),
               deadline=dur(profile.deadline), lifespan=dur(profile.lifespan),
               liveliness=QosLiveliness(int(profile.liveliness)),
               liveliness_lease_duration=dur(profile.liveliness_lease_duration),
               avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))
