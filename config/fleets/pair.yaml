# The paper's two quadrotors side by side, 3 m apart: the large one and the small one, each with its
# own nonidentical rotors, gains and smc_oc, each flying the path through A-D from its own start.
# `quad-smc simulate --fleet pair` (docs/fleet.md).
fleet:
  seed: 0
  min_separation: 0.5          # [m]
  vehicles:
    - name: large
      vehicle: large
      rotor_set: nonidentical
      start: [0.0, 0.0, 0.0]   # x, y [m], yaw [deg]
      controller: smc_oc
      mission: waypoints
    - name: small
      vehicle: small
      rotor_set: nonidentical
      start: [3.0, 0.0, 0.0]
      controller: smc_oc
      mission: waypoints
