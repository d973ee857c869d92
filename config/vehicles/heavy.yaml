# Heavy quadrotor, 10 kg class: a 1.1 m (motor to motor) "x" frame with 22"
# propellers on large brushless motors, 12S LiPo.
#
# ASSUMED VALUES, none measured: a plausible vehicle of this class, chosen
# to be two orders of magnitude heavier than the micro quadrotor.
# - inertia: ~6 kg of body and battery near the centre plus four 0.4 kg motor
#   and propeller sets at 0.55 m (each adds m d^2 / 2 about x and y in an x frame);
# - k: hover at 300 rad/s (2,860 rpm), thrust-to-weight 2.25 at rotor_speed_max;
# - alpha: 216 W of shaft power per rotor at hover (~86 W/kg, heavy-lift class);
# - rotor_inertia: a 60 g, 0.56 m carbon propeller (m L^2 / 12) with the motor bell.
# The nonidentical set differs by a few percent between rotors.
#
# Rotors are numbered counter-clockwise seen from above, rotor 1 front-left
# (+x, +y); spin +1 = counter-clockwise seen from above. Body frame FLU, SI units.
/**:
  ros__parameters:
    vehicle:
      name: heavy
      mass: 10.0                     # kg, with battery
      inertia: [0.35, 0.35, 0.60]    # kg m^2
      gravity: 9.81
      frame: x
      arm_length: 0.55               # m
      spin: [1, -1, 1, -1]
      rotor_inertia: 2.0e-3          # kg m^2
      motor_time_constant: 0.05      # s
      rotor_speed_min: 60.0          # rad/s, idle while armed
      rotor_speed_max: 450.0         # rad/s
      motor_power_max: 1500.0        # W (informative)
      body_drag: [0.0, 0.0, 0.0]
      h_force: 0.0
      nominal:
        k: 2.725e-4                  # N s^2/rad^2 -> hover at 300 rad/s
        alpha: 8.0e-6                # N m s^2/rad^2 -> 0.72 N m, 216 W per rotor at hover
      rotor_sets:
        identical:
          k: [2.725e-4, 2.725e-4, 2.725e-4, 2.725e-4]
          alpha: [8.0e-6, 8.0e-6, 8.0e-6, 8.0e-6]
        nonidentical:                # -3, +2, +2.5, -1.5 % lift; +2, -2, -3, +3 % drag
          k: [2.64325e-4, 2.7795e-4, 2.793125e-4, 2.684125e-4]
          alpha: [8.16e-6, 7.84e-6, 7.76e-6, 8.24e-6]
