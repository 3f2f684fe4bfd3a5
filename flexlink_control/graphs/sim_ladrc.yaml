# Simulated Table I arm under the ladrc law: plant + ESO + controller + trajectory.
#   flexlink launch sim_ladrc [--mode lockstep|realtime] [--duration S] [--record DIR] [--metrics]
#                               [--layout processes]
# The plant owns time (/clock in lockstep); the launcher sets its mode and duration.
# Layout: all four nodes in one container (one process, one executor). Measured on this 2-core machine
# (README "Benchmarks"): lockstep 3.9x real time in one process, 2.3x with the plant alone and the three
# control nodes together, 1.2x with a process per node; realtime 1 kHz deadline misses 0.2 %, 4 %, 40 %.
# Every sample goes plant -> eso, trajectory -> controller -> plant: a hop between processes costs about
# 50 us of publishing plus a process switch, a hop inside one process a few microseconds. The plant's
# realtime loop keeps its own thread (absolute deadlines, thread_priority); a recorder (--record) is an
# observer in the launcher's process.
plant: plant
nodes:
  - {name: plant, package: flexlink_sim, executable: plant, container: sim}
  - {name: eso, package: flexlink_control, executable: eso, container: sim}
  - {name: controller, package: flexlink_control, executable: controller, container: sim}
  - {name: trajectory, package: flexlink_control, executable: trajectory, container: sim}
parameters:
  plant:
    ros__parameters:
      min_subscribers: 3  # eso, controller, trajectory subscribe joint_states before time starts
      # the realtime loop thread only, where permitted (else one warning); measured here, 20 s realtime runs:
      # within the run-to-run spread on this virtual machine (100-500 misses of 20 000 with or without), but
      # lock_memory gave the lowest worst-case latency in both rounds (3.8-4.6 ms against 6-17 ms)
      thread_priority: 50
      lock_memory: true
  # eso, controller and trajectory are stamp-driven and read no clock: without use_sim_time they need no
  # /clock subscription (three more takes and callbacks per sample: 20-40 % of the lockstep rate, measured)
  eso:
    ros__parameters: {use_sim_time: false}
  trajectory:
    ros__parameters: {use_sim_time: false}
  controller:
    ros__parameters:
      use_sim_time: false
      law: ladrc
