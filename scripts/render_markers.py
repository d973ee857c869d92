"""Draw one MarkerArray of a recorded flight as a picture: what RViz or Foxglove show of the visualizer.

    .venv/bin/python scripts/render_markers.py BAG -o docs/img/visualization.png [--at SECONDS]

For docs and issues on a machine without a display or RViz: the markers as the visualizer published them
(a flight flown with `quad-smc fly --visualize --record BAG`), drawn with matplotlib in the odom frame.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from quad_sim.rotation import quat_to_matrix  # noqa: E402
from quad_smc.bags.flights import open_bag  # noqa: E402


def markers_at(bag: Path, topic: str, at: float | None):
    reader = open_bag(bag)
    try:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise SystemExit(f"{bag}: no {topic} (fly with --visualize --record)")
        chosen = None
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.markers[0].header.stamp if msg.markers else None
            if stamp is None:
                continue
            t = stamp.sec + stamp.nanosec * 1e-9
            chosen = (t, msg)
            if at is not None and t >= at:
                break
        return chosen
    finally:
        reader.close()


def draw(markers, ax) -> None:
    for m in markers:
        c = (m.color.r, m.color.g, m.color.b)
        p = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
        o = m.pose.orientation
        rot = quat_to_matrix(np.array([[o.w, o.x, o.y, o.z]]))[0]
        pts = np.array([[q.x, q.y, q.z] for q in m.points]).reshape(-1, 3)
        if m.ns == "arms":
            world = p + pts @ rot.T
            for a, b in zip(world[::2], world[1::2]):
                ax.plot(*zip(a, b), color=c, lw=3)
        elif m.ns == "rotors":
            phi = np.linspace(0, 2 * np.pi, 40)
            disk = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)]) * m.scale.x / 2
            world = p + disk @ rot.T
            ax.plot_trisurf(world[:, 0], world[:, 1], world[:, 2], color=c, alpha=0.9, shade=False)
            ax.plot(*world.T, color="k", lw=0.5)
            ax.text(*(p + [0, 0, 0.04]), f"rotor_{m.id + 1}", fontsize=7)
        elif m.ns == "path":
            ax.plot(*pts.T, color=c, lw=1.2, label="path flown")
        elif m.ns == "waypoints":
            ax.scatter(*pts.T, color=c, s=40, label="waypoints")
        elif m.ns == "waypoint_names":
            ax.text(*p, m.text, color=c, fontsize=11, fontweight="bold")
        elif m.ns == "setpoint":
            ax.scatter(*p, color=c, s=60, marker="o", label="setpoint")
        elif m.ns == "body":
            ax.scatter(*p, color=c, s=80, marker="s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path)
    ap.add_argument("-o", "--output", type=Path, required=True)
    ap.add_argument("--at", type=float, default=None, help="the first array stamped at or after this [s] "
                    "(default: the last)")
    ap.add_argument("--topic", default="/quad/visualization")
    args = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    found = markers_at(args.bag, args.topic, args.at)
    if found is None:
        raise SystemExit(f"{args.bag}: {args.topic} holds no markers")
    t, msg = found
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    draw(msg.markers, ax)
    ax.set_xlabel("x [m] (odom)")
    ax.set_ylabel("y [m] (odom)")
    ax.set_zlabel("z [m]")
    ax.set_zlim(0, 1.6)
    ax.set_box_aspect((1, 1, 0.6))
    ax.view_init(elev=28, azim=-125)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{args.topic} at t = {t:.2f} s, frame {msg.markers[0].header.frame_id}", fontsize=10)
    fig.tight_layout()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=100)
    print(args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
