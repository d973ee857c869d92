# Small quadrotor of the paper: ~0.7 kg, 45 W brushless motors, 12 V 3 Ah LiPo, "x" frame.
#
# ASSUMED VALUES. The paper's Table 2 (mass, arm length, inertias) and its
# identified k_i / alpha_i are lost from our copy; every number below is a
# plausible choice for a vehicle of this class, not a figure from the paper.
# The nonidentical rotor set differs by a few percent between rotors.
#
# Rotors are numbered counter-clockwise seen from above, rotor 1 front-left
# (+x, +y); spin +1 = counter-clockwise seen from above. Body frame FLU, SI units.
/**:
  ros__parameters:
    vehicle:
      name: small
      mass: 0.7
      inertia: [0.0075, 0.0078, 0.0135]
      gravity: 9.81
      frame: x
      arm_length: 0.18
      spin: [1, -1, 1, -1]
      rotor_inertia: 2.5e-5
      motor_time_constant: 0.015
      rotor_speed_min: 100.0
      rotor_speed_max: 850.0         # ~43 W of shaft power at alpha below
      motor_power_max: 45.0
      body_drag: [0.0, 0.0, 0.0]
      h_force: 0.0
      nominal:
        k: 4.77e-6                   # hover at 600 rad/s
        alpha: 7.0e-8
      rotor_sets:
        identical:
          k: [4.77e-6, 4.77e-6, 4.77e-6, 4.77e-6]
          alpha: [7.0e-8, 7.0e-8, 7.0e-8, 7.0e-8]
        nonidentical:                # -2, +3, +1, -3 % lift; -2, +2, +3, -3 % drag
          k: [4.6746e-6, 4.9131e-6, 4.8177e-6, 4.6269e-6]
          alpha: [6.86e-8, 7.14e-8, 7.21e-8, 6.79e-8]
