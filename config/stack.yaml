# The flight stack, described once. `quad-smc fly`, launch/flight.launch.py and
# the tests start it from here (quad_smc/stack/description.py turns it and the arguments
# into nodes). Per node: its executable, its parameter files (config/-relative;
# "{gains}" is the controller's gains file, resolved from the vehicle), the
# parameters it always gets, whether it runs on simulated time, and which
# plant it belongs with (sim: only when the simulator is the plant). With
# processes one the nodes share the `stack` container, but for observers.
# The namespace is an argument of the stack (`fly --namespace`, launch
# namespace:=, default /quad), not of this file.
nodes:
  simulator:
    executable: simulator
    plant: sim
    params_files: [simulator.yaml]
    params:
      # simulated time starts once the controller and the tracker listen
      wait_for_subscribers: [imu/data, odom]
      # each step's sonar sample and the setpoint answering its odometry are in before its IMU sample
      # (odom too with the controller's altitude_source odometry or fused; quad_smc/stack/description.py adds it then);
      # in a step without an IMU sample, its /clock is acknowledged once the controller's IMU watch ran on it
      lockstep_inputs: [sonar/range, setpoint, /clock]
  attitude_controller:
    executable: attitude_controller
    params_files: ["{gains}"]
    sim_time: true
    params:
      # under simulated time, no answer (and in lockstep no time) until the tracker's ends are in the graph
      wait_for_graph: [setpoint, mode]
  position_tracker:
    executable: position_tracker
    params_files: [tracker.yaml]
    sim_time: true
  recorder:
    executable: recorder
    optional: true          # only with --record (launch: record:=DIR)
    observer: true          # in a process of its own: its exit does not stop the flight
    params_files: []
    sim_time: true
  visualizer:
    executable: visualizer
    optional: true          # only with --visualize (launch: visualize:=true)
    observer: true
    params_files: []        # the vehicle, and the mission's targets from the tracker's parameters
