# The paper's path through the waypoints A-D (the tracker's defaults, config/tracker.yaml), for
# `quad-smc follow config/paths/abcd.yaml`: a FollowPath goal (docs/actions.md).
frame: odom          # odom, or the tracker's map_frame (map)
speed: 0.5           # [m/s]; 0 or left out: the tracker's speed_limit
poses:
  - {id: A, x: 1.5, y: 0.0, z: 1.0}
  - {id: B, x: 1.5, y: 1.5, z: 1.0}
  - {id: C, x: 0.0, y: 1.5, z: 1.0}
  - {id: D, x: 0.0, y: 0.0, z: 1.0}
