# Four large quadrotors on a 3 m grid, each with its own rotors: a random set within +-5 % of the
# nonidentical one, drawn from the vehicle's own stream (the fleet's seed and its name).
# `quad-smc simulate --fleet four` (docs/fleet.md).
fleet:
  seed: 0
  min_separation: 0.5          # [m]
  vehicles:
    - {name: q1, vehicle: large, rotor_spread: 5.0, start: [0.0, 0.0, 0.0], controller: smc_oc, mission: waypoints}
    - {name: q2, vehicle: large, rotor_spread: 5.0, start: [3.0, 0.0, 0.0], controller: smc_oc, mission: waypoints}
    - {name: q3, vehicle: large, rotor_spread: 5.0, start: [0.0, 3.0, 0.0], controller: smc_oc, mission: waypoints}
    - {name: q4, vehicle: large, rotor_spread: 5.0, start: [3.0, 3.0, 0.0], controller: smc_oc, mission: waypoints}
