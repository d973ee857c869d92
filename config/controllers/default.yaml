# Default gains of the attitude/altitude controller: any vehicle without a gains file of its own
# name (config/controllers/<vehicle>.yaml) flies with these. The laws give axis accelerations and
# the controller multiplies them by the vehicle's own inertias and mass, so the same gains fly a
# 30 g and a 10 kg quadrotor (docs/controllers.md, "Any size of vehicle").
# Per-axis lists are [roll, pitch, yaw, altitude]. How they were chosen: docs/controllers.md.
/**/attitude_controller:
  ros__parameters:
    controller: smc_oc
    gains:
      smc:                              # shared by smc, adaptive_smc and smc_oc
        lambda: [4.0, 4.0, 2.0, 2.0]    # 1/s
        M: [10.0, 10.0, 2.0, 4.0]       # rad/s^2 | m/s^2
        boundary_layer: [1.0, 1.0, 0.5, 0.5]
      smc_oc:
        C: [60.0, 60.0, 6.0, 20.0]      # 1/s^3
        integral_limit: [12.0, 12.0, 2.0, 3.0]
      adaptive_smc:
        gamma: [20.0, 20.0, 5.0, 5.0]
        M_max: [30.0, 30.0, 6.0, 12.0]
        dead_zone: [0.02, 0.02, 0.02, 0.02]
      pid:
        kp: [40.0, 40.0, 8.0, 16.0]
        ki: [20.0, 20.0, 4.0, 8.0]
        kd: [14.0, 14.0, 6.0, 10.0]
        integral_limit: [12.0, 12.0, 2.0, 3.0]
        derivative_cutoff_hz: 20.0
      integration_band: [0.35, 0.35, 0.5, 0.3]
    filter:
      enabled: true
      order: 2
      cutoff_ratio: 0.05
    altitude_observer_bandwidth: 6.0
