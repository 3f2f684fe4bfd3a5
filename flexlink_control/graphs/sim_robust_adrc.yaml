# Simulated Table I arm under the robust_adrc law: plant + ESO + controller + trajectory.
#   flexlink launch sim_robust_adrc [--mode lockstep|realtime] [--duration S] [--metrics] [--layout processes]
# The plant owns time (/clock in lockstep); the launcher sets its mode and duration.
# Layout (measured, README "Benchmarks"): the plant alone, the three control nodes in one container. The
# control nodes answer every sample together, so in one process the hops between them cost no process
# switch and one executor wakes once per sample for all three; the plant keeps its own process (its loop
# and integrator do not wait behind the control callbacks); a recorder is always its own process.
plant: plant
nodes:
  - {name: plant, package: flexlink_sim, executable: plant}
  - {name: eso, package: flexlink_control, executable: eso, container: control}
  - {name: controller, package: flexlink_control, executable: controller, container: control}
  - {name: trajectory, package: flexlink_control, executable: trajectory, container: control}
parameters:
  plant:
    ros__parameters:
      min_subscribers: 3  # eso, controller, trajectory subscribe joint_states before time starts
  # eso, controller and trajectory are stamp-driven and read no clock: without use_sim_time they need no
  # /clock subscription (three more takes and callbacks per sample: 20-40 % of the lockstep rate, measured)
  eso:
    ros__parameters: {use_sim_time: false}
  trajectory:
    ros__parameters: {use_sim_time: false}
  controller:
    ros__parameters:
      use_sim_time: false
      law: robust_adrc
