"""`recorder`: record topics into a rosbag2 bag (MCAP or sqlite3) with `rosbags`.

Subscribes raw (the serialized bytes go into the bag as they arrive: no
deserialise and serialise again), with each topic's publishers' reliability,
and stores the offered QoS profiles and message types in the bag's metadata.
Topics are discovered as they appear. The bag is closed cleanly on SIGINT and
SIGTERM with every received message in it; a write error (full or unwritable
disk) closes it with what was written, says so, and exits 1. MCAP chunks are
written out every ``chunk_duration`` (0.5 s): killed or unpowered, the
recorder loses at most that, and ``quad-smc bag recover`` makes the rest a
readable bag again.
"""
from __future__ import annotations

import sys

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from quad_sim.config import ConfigError, Param

from ..bags.writer import STORAGES, BagWriter, rclpy_qos_to_rosbags
from ..ros.messages import message_class
from ..ros.node import SchemaParameters, run_node
from ..stack.parameters import EXECUTOR

SCHEMA = (
    Param("output", "str", "flight_bag", "bag folder to create (must not exist)"),
    Param("storage", "str", "mcap", "storage plugin", choices=STORAGES),
    Param("topics", "str[]", ["{namespace}/", "/clock", "/diagnostics"],
          "topics to record; an entry ending in / records everything below it; {namespace} is this node's"),
    Param("all_topics", "bool", False, "record every topic discovered (same as an empty topics list)"),
    Param("discovery_period", "float", 0.2, "how often to look for new topics (wall time) [s]", low=0.01, high=10.0),
    Param("chunk_duration", "float", 0.5, "MCAP: write a chunk out (and sync it to the disk) once it spans this "
          "long (bag time, or wall time without messages): a recorder that dies loses at most that; 0: rosbags' "
          "own chunks of 1 MiB [s]", low=0.0, high=600.0),
    Param("chunk_size", "int", 2**20, "MCAP: ... or once it holds this many bytes", low=4096, high=2**30),
    EXECUTOR,
)

TOPICS = """subscribes (raw) every matching topic; publishes nothing."""


class WriteFailed(RuntimeError):
    pass


class Recorder(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        super().__init__("recorder", **options)
        self.params = SchemaParameters(self, SCHEMA, read_only=[p.name for p in SCHEMA])
        ns = self.get_namespace().rstrip("/")
        self.patterns = [t.replace("{namespace}", ns) for t in self.params["topics"]]
        self.everything = self.params["all_topics"] or not self.patterns
        sim_time = bool(self.get_parameter("use_sim_time").value)
        p = self.params
        self.bag = BagWriter(p["output"], p["storage"], receive_clock="simulated" if sim_time else "system",
                             chunk_duration=p["chunk_duration"], chunk_size=p["chunk_size"])
        if self.bag.chunking not in ("", "off"):
            self.get_logger().warning(self.bag.chunking)
        self.subs = {}
        self.failed = ""
        # Discovery runs on a steady clock: under use_sim_time there may be no /clock yet.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.params["discovery_period"], self._discover, clock=steady)
        if p["chunk_duration"] > 0:          # a chunk waiting for messages that do not come is written out too
            self.create_timer(min(p["chunk_duration"] / 4, 1.0), self._bound_chunk, clock=steady)
        self.get_logger().info(f"recording {'all topics' if self.everything else ', '.join(self.patterns)} "
                               f"into {self.params['output']} ({self.params['storage']})")
        self._discover()

    def _wanted(self, topic: str) -> bool:
        if topic.endswith("/_action/status") or "/_action/" in topic or topic in ("/rosout", "/parameter_events"):
            return self.everything and topic == "/rosout"
        return self.everything or any(topic == p or (p.endswith("/") and topic.startswith(p)) for p in self.patterns)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subs or not self._wanted(topic) or len(types) != 1:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            msgtype = types[0]
            offered = [i.qos_profile for i in infos]
            reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
            qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE if reliable
                             else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL
                             if all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
                             else DurabilityPolicy.VOLATILE)
            try:
                self.bag.add(topic, msgtype, [rclpy_qos_to_rosbags(q) for q in offered])
                cls = message_class(msgtype)
            except (ConfigError, ImportError, AttributeError) as exc:
                self.get_logger().warning(f"not recording {topic}: {exc}")
                self.subs[topic] = None
                continue
            self.subs[topic] = self.create_subscription(cls, topic, lambda data, t=topic: self._on_message(t, data),
                                                        qos, raw=True)
            self.get_logger().info(f"recording {topic} [{msgtype}]")

    def _bound_chunk(self) -> None:
        try:
            self.bag.bound_chunk()
        except OSError as exc:
            self.failed = self.bag.error = f"{self.params['output']}: write failed ({exc.strerror})"
            raise WriteFailed(self.failed) from None

    def _on_message(self, topic: str, data: bytes) -> None:
        if not self.bag.write(topic, self.get_clock().now().nanoseconds, data) and not self.failed:
            self.failed = self.bag.error
            raise WriteFailed(self.failed)

    _closed = False

    def close(self) -> None:
        """Close the bag (once): at the end of its own loop, or when a container destroys the node."""
        if self._closed or not hasattr(self, "bag"):     # closed, or never opened (a bad parameter)
            return
        self._closed = True
        self.bag.close()
        total = sum(self.bag.counts.values())
        self.get_logger().info(f"bag {self.params['output']} closed: {total} messages on {len(self.bag.counts)} topics")

    def destroy_node(self):
        self.close()
        super().destroy_node()


def _spin(node: Recorder) -> None:
    from ..ros.executors import own_executor
    executor = own_executor(node)
    try:
        executor.spin()
    except WriteFailed as exc:
        node.get_logger().error(str(exc))
        node.close()
        sys.exit(1)
    finally:
        executor.shutdown()
        node.close()


def main(args=None) -> int:
    return run_node("recorder", Recorder, (__doc__, SCHEMA, TOPICS), spin=_spin, argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
