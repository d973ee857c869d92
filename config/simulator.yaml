# Simulator settings. Sensor figures: the paper gives only the angle noise
# (zero-mean Gaussian, variance 0.34 deg^2, applied to the gyro as deg^2/s^2
# too); the rest are typical of MEMS IMUs, ultrasonic rangers and motion capture.
/**/simulator:
  ros__parameters:
    vehicle: large                    # config/vehicles/<name>.yaml, or a path
    rotor_set: nonidentical           # the plant's truth: identical | nonidentical
    seed: 0
    physics_rate: 1000.0              # Hz, RK4
    lockstep: true                    # wait for the command answering each IMU sample
    lockstep_timeout: 0.5             # s of wall time
    real_time_factor: 1.0             # pace when not in lockstep
    command_timeout: 0.1              # s without a command -> motors off
    clock_rate: 100.0                 # Hz of /clock: node clocks step 10 ms (stamps exact)
    initial_position: [0.0, 0.0, 0.0] # on the ground
    sensors:
      imu_rate: 500.0                 # Hz
      sonar_rate: 50.0                # Hz
      odom_rate: 100.0                # Hz
      angle_noise_deg: 0.5830952      # std = sqrt(0.34)
      gyro_noise_deg_s: 0.5830952
      gyro_bias_deg_s: [0.0, 0.0, 0.0]
      accel_noise: 0.05               # m/s^2
      accel_bias: [0.0, 0.0, 0.0]
      sonar_noise: 0.01               # m
      sonar_min_range: 0.02           # m
      sonar_max_range: 4.0            # m
      sonar_field_of_view_deg: 30.0
      odom_position_noise: 0.001      # m
      odom_angle_noise_deg: 0.1
      odom_velocity_noise: 0.01       # m/s
      odom_rate_noise_deg_s: 0.5
