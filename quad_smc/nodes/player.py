"""`player`: publish a rosbag2 bag's messages with their original timing.

Messages go out as the serialized bytes the bag holds (no deserialise and
serialise again), in the bag's order, paced on the wall clock by their bag
timestamps divided by ``rate``. ``/clock`` in the bag is published like any
topic, so ``use_sim_time`` nodes follow it; with ``clock: true`` and no
recorded /clock the player publishes one from the bag timestamps.
"""
from __future__ import annotations

import time
from pathlib import Path

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from quad_sim.config import ConfigError, Param

from ..ros.messages import message_class
from ..ros.node import SchemaParameters, run_node
from ..ros.qos import CLOCK_QOS

SCHEMA = (
    Param("bag", "str", "", "the bag folder (or file) to play"),
    Param("rate", "float", 1.0, "playback speed (2 = twice as fast)", low=0.01, high=1000.0),
    Param("loop", "bool", False, "start again at the end"),
    Param("topics", "str[]", [], "only these topics (empty: all)"),
    Param("remap", "str[]", [], "topic renames 'FROM:=TO'"),
    Param("start_offset", "float", 0.0, "skip this much of the bag's start [s]", low=0.0, high=1e7),
    Param("clock", "bool", False, "publish /clock from the bag timestamps when the bag has no /clock"),
    Param("wait_for_subscribers", "float", 0.0, "wait up to this long for a subscriber on each topic [s]",
          low=0.0, high=60.0),
    Param("delay", "float", 0.0, "then wait this long before playing: a subscriber seen here may still be "
          "matching this node on its side, and misses what comes before (as ros2 bag play --delay) [s]",
          low=0.0, high=3600.0),
)

TOPICS = """publishes every recorded topic (or those in 'topics'), renamed by 'remap'."""


def parse_remaps(remaps) -> dict[str, str]:
    out = {}
    for r in remaps:
        src, sep, dst = r.partition(":=")
        if not sep or not src or not dst:
            raise ConfigError(f"parameter 'remap': '{r}' is not FROM:=TO")
        out[src] = dst
    return out


class Player(Node):
    def __init__(self, **options):      # rclpy Node options: cli_args, context, ... (a container's)
        super().__init__("player", **options)
        self.params = SchemaParameters(self, SCHEMA)
        p = self.params
        if not p["bag"]:
            raise ConfigError("parameter 'bag': give the bag to play (-p bag:=PATH)")
        self.path = Path(p["bag"])
        if not self.path.exists():
            raise ConfigError(f"parameter 'bag': {self.path} does not exist")
        self.remap = parse_remaps(p["remap"])
        self.published = 0

    def play(self) -> None:
        from ..bags.flights import open_bag
        p = self.params
        reader = open_bag(self.path)          # a damaged bag: the error names `quad-smc bag recover`
        try:
            conns = [c for c in reader.connections if not p["topics"] or c.topic in p["topics"]]
            missing = set(p["topics"]) - {c.topic for c in reader.connections}
            if missing:
                raise ConfigError(f"parameter 'topics': not in the bag: {sorted(missing)}")
            pubs = {}
            for c in conns:
                name = self.remap.get(c.topic, c.topic)
                qos = (CLOCK_QOS if c.topic == "/clock"
                       else QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
                pubs[c.id] = self.create_publisher(message_class(c.msgtype), name, qos)
            synth_clock = p["clock"] and not any(c.topic == "/clock" for c in conns)
            clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS) if synth_clock else None
            deadline = time.monotonic() + p["wait_for_subscribers"]
            while time.monotonic() < deadline and any(pub.get_subscription_count() == 0 for pub in pubs.values()):
                time.sleep(0.05)
            time.sleep(p["delay"])
            start = reader.start_time + int(p["start_offset"] * 1e9)
            self.get_logger().info(f"playing {self.path}: {len(conns)} topics at x{p['rate']:g}")
            while self.context.ok():
                wall0 = time.monotonic()
                for conn, t_ns, raw in reader.messages(connections=conns, start=start):
                    wait = wall0 + (t_ns - start) / 1e9 / p["rate"] - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                    if not self.context.ok():
                        return
                    if clock_pub is not None:
                        msg = Clock()
                        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
                        clock_pub.publish(msg)
                    pubs[conn.id].publish(bytes(raw))
                    self.published += 1
                if not p["loop"]:
                    break
            for pub in pubs.values():      # reliable subscribers get the last messages before we exit
                pub.wait_for_all_acked(Duration(seconds=2.0))
            self.get_logger().info(f"played {self.published} messages")
        finally:
            reader.close()


def main(args=None) -> int:
    return run_node("player", Player, (__doc__, SCHEMA, TOPICS), spin=lambda node: node.play(), argv=args)


if __name__ == "__main__":
    raise SystemExit(main())
