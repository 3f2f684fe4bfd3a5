# The FLEXGAGE/SRV02 rig emulated by the hardware bridge's virtual board, under robust ADRC, at 1 kHz: the
# bridge, ESO, controller and trajectory in one container, in real time (the hardware has no lockstep).
#   flexlink launch virtual_robust_adrc [--duration S] [--record DIR] [--metrics] [--layout processes]
# For the real rig copy this file, set board: quanser (and card_type/card_id), drop auto_arm, lower
# voltage_limit for a first run and arm by hand: flexlink bridge arm (flexlink_hw/README.md).
# Layout: the four nodes in one container (one process, one executor), as ros2_control's controller
# manager runs hardware components and controllers together: a sample goes bridge -> eso, trajectory ->
# controller -> bridge as Python calls (flexlink.ros.intra). The bridge keeps its loop thread (board,
# observer, safety, the 0 V decisions); its stop puts 0 V before anything else ends. The virtual board runs
# in a process of its own, as a card is hardware outside the bridge's process: the container SIGKILLed, the
# board's watchdog puts 0 V (board_watchdog). --layout processes runs a process per node over DDS; --only
# splits the graph over two hosts (README "Two hosts").
plant: hardware_bridge
# the rig container's executor thread (it runs the control nodes and holds the GIL the bridge's loop thread
# takes back after each read and write): SCHED_FIFO below the loop thread's 50, so an ordinary process
# cannot preempt it while the loop waits (flexlink_hw.bridge_node: what the loop thread needs)
containers:
  rig: {thread_priority: 49}
modes: [realtime]
nodes:
  - {name: hardware_bridge, package: flexlink_hw, executable: hardware_bridge, container: rig}
  - {name: eso, package: flexlink_control, executable: eso, container: rig}
  - {name: controller, package: flexlink_control, executable: controller, container: rig}
  - {name: trajectory, package: flexlink_control, executable: trajectory, container: rig}
parameters:
  hardware_bridge:
    ros__parameters:
      board: virtual
      auto_arm: true  # virtual board only: arm once the controller's commands are fresh
      min_subscribers: 3  # eso, controller, trajectory subscribe joint_states before the run starts
      thread_priority: 50  # the loop thread only (SCHED_FIFO where permitted; a warning otherwise)
      lock_memory: true  # no page faults in the loop (the lowest worst-case latency measured in the sim)
      # command_timeout: the documented 10 ms default; control at the board's 1 kHz (publish_every 1)
      # the card's own watchdog, past the command timeout (a late command disarms, it does not fault):
      # the last guard when the bridge's process dies or hangs (0 V 12 ms after its last write)
      board_watchdog: 0.012
  eso:
    ros__parameters:
      # the bridge's joint_states come from the modal observer; 100 rad/s keeps the encoder's
      # quantisation (1.5 mrad) out of f_hat better than 250 on this rig. The observer computes mode 1's
      # pull on the hub from the measured modal state along the FLEXGAGE's data-sheet model (model.*,
      # flexlink.hw.rig.FLEXGAGE; the controller's is the same), designed for a link 20 % stiffer
      # (pull_gain), and estimates only the rest in f_hat. With the controller's modal damping (kf) the
      # certificate (flexlink stability, one sample of delay) finds this set stable on every rig of
      # EI -25..+25 %, zeta 0.01..0.03, I_M -15..+15 %, payload 0..50 g (delay margin >= 7 samples,
      # slowest decay 0.78 1/s); the paper's ESO under a hub-only law loses half of them.
      # Commission a real rig with flexlink identify (flexlink_hw/README.md section 9).
      observer_modes: 1
      pull_gain: 1.2
      omega0: 100.0
      h: 0.001  # the published rate: the board's 1 kHz
      b0: 434.74  # b_hat = sqrt(b_min b_max) below; the FLEXGAGE model's b = 1/M_r* = 435
      model.I_M: 0.00228
      model.L: 0.419
      model.rho: 0.155
      model.EI: 0.186
      model.Mc: 0.0
      model.zeta: 0.03
  controller:
    ros__parameters:
      law: robust_adrc
      b_min: 350.0  # brackets b = 435 of the FLEXGAGE model (A2)
      b_max: 540.0
      lambda: 20.0
      Ks: 1.0
      phi: 0.05  # boundary layer: sign(s) chatters through the encoder's quantisation
      kf: 30.0  # 1/s: modal damping along model.* (the loop's slowest decay 3.7 1/s; 0.6 without)
      torque_limit: 0.7  # N m, about 5.5 V at rest: inside the bridge's 6 V voltage_limit
      model.I_M: 0.00228  # the eso's model, the FLEXGAGE data sheet
      model.L: 0.419
      model.rho: 0.155
      model.EI: 0.186
      model.Mc: 0.0
      model.zeta: 0.03
  trajectory:
    ros__parameters:
      t0: 3.0  # the move starts 3 s after the first sample: node start-up on a loaded machine took
               # up to 2.9 s before the first command, and the bridge arms on it
