# Large quadrotor of the paper: ~1.5 kg, 100 W brushless motors, 12 V 5 Ah LiPo, "+" frame.
#
# ASSUMED VALUES. The paper's Table 1 (mass, arm length, inertias) and its
# identified k_i / alpha_i are lost from our copy; every number below is a
# plausible choice for a vehicle of this class, not a figure from the paper.
# The nonidentical rotor set differs by a few percent between rotors, as
# thrust-stand measurements of one production batch do.
#
# Rotors are numbered counter-clockwise seen from above, rotor 1 on the front
# (+x) arm; spin +1 = counter-clockwise seen from above. Body frame FLU, SI units.
/**:
  ros__parameters:
    vehicle:
      name: large
      mass: 1.5                      # kg, with battery
      inertia: [0.019, 0.019, 0.036] # kg m^2 about body x, y, z
      gravity: 9.81
      frame: plus
      arm_length: 0.25               # m
      spin: [1, -1, 1, -1]
      rotor_inertia: 6.0e-5          # kg m^2, 10" propeller with motor bell
      motor_time_constant: 0.02      # s
      rotor_speed_min: 80.0          # rad/s, idle while armed
      rotor_speed_max: 750.0         # rad/s, ~100 W of shaft power at alpha below
      motor_power_max: 100.0         # W
      body_drag: [0.0, 0.0, 0.0]     # N s/m (off by default, as in the paper's model)
      h_force: 0.0
      nominal:                       # what a controller assumes: one k and alpha for all rotors
        k: 1.47e-5                   # N s^2/rad^2 -> hover at 500 rad/s
        alpha: 2.4e-7                # N m s^2/rad^2 -> 60 mN m, 30 W per rotor at hover
      rotor_sets:
        identical:
          k: [1.47e-5, 1.47e-5, 1.47e-5, 1.47e-5]
          alpha: [2.4e-7, 2.4e-7, 2.4e-7, 2.4e-7]
        nonidentical:                # +1.8 %, +3.5 %, -1.5 %, -2.5 % lift; +3, -3, -1, +2 % drag
          k: [1.4965e-5, 1.52145e-5, 1.44795e-5, 1.43325e-5]
          alpha: [2.472e-7, 2.328e-7, 2.376e-7, 2.448e-7]
