# Micro quadrotor, Crazyflie class: ~33 g, brushed coreless motors, 1S LiPo, "x" frame.
#
# Figures of published Crazyflie 2.x identifications (mass, inertias, arm,
# k, alpha, speed range, a slow first-order motor): a vehicle two orders of
# magnitude lighter than the paper's, so nothing in the stack may assume
# their size. The rotor inertia is ASSUMED (a 45 mm propeller on a 7 mm
# motor); the nonidentical set differs by a few percent between rotors. With
# its 0.13 s motor a step take-off tolerates less mismatch than the paper's
# vehicles do (docs/controllers.md, "Any size of vehicle").
#
# Rotors are numbered counter-clockwise seen from above, rotor 1 front-left
# (+x, +y); spin +1 = counter-clockwise seen from above. Body frame FLU, SI units.
/**:
  ros__parameters:
    vehicle:
      name: micro
      mass: 0.0328                   # kg, with battery
      inertia: [1.68e-5, 1.68e-5, 2.98e-5]   # kg m^2
      gravity: 9.81
      frame: x
      arm_length: 0.046              # m
      spin: [1, -1, 1, -1]
      rotor_inertia: 1.0e-8          # kg m^2 (assumed)
      motor_time_constant: 0.13      # s: the slow brushed motor
      rotor_speed_min: 879.0         # rad/s
      rotor_speed_max: 2431.0        # rad/s
      motor_power_max: 4.0           # W (informative)
      body_drag: [0.0, 0.0, 0.0]
      h_force: 0.0
      nominal:
        k: 1.986e-8                  # N s^2/rad^2 -> hover at 2013 rad/s
        alpha: 1.398e-10             # N m s^2/rad^2
      rotor_sets:
        identical:
          k: [1.986e-8, 1.986e-8, 1.986e-8, 1.986e-8]
          alpha: [1.398e-10, 1.398e-10, 1.398e-10, 1.398e-10]
        nonidentical:                # +2, -3, +1, -2 % lift; -2, +3, +2, -3 % drag
          k: [2.02572e-8, 1.92642e-8, 2.00586e-8, 1.94628e-8]
          alpha: [1.37004e-10, 1.43994e-10, 1.42596e-10, 1.35606e-10]
