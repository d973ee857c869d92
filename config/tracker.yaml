# Position tracker: hover point and the path through A, B, C, D (paper Fig. 21;
# the paper's coordinates are lost, this 1.5 m square is ours). odom frame, m.
/**/position_tracker:
  ros__parameters:
    mission: hover                    # hover | waypoints
    hover_position: [0.0, 0.0, 1.0]   # the paper's altitude setpoint: 1.0 m
    waypoints:
      names: [A, B, C, D]
      x: [1.5, 1.5, 0.0, 0.0]
      y: [0.0, 1.5, 1.5, 0.0]
      z: [1.0, 1.0, 1.0, 1.0]
    acceptance_radius: 0.15           # m
    hold_time: 2.0                    # s
    speed_limit: 0.5                  # m/s along the path
    accel_limit: 0.15                 # m/s^2: the reference slows down before each waypoint (no overshoot)
    kp: 1.5                           # 1/s^2
    kd: 2.2                           # 1/s
    max_tilt_setpoint_deg: 15.0
    yaw_deg: 0.0                      # the paper: 0 deg from north
