"""QoS profiles of the flexlink topics, chosen for a 1 kHz control loop.

CONTROL_QOS (joint_states, reference, eso/estimate, torque_command, controller/status):
- RELIABLE: in lockstep a lost sample is a lost step (the plant would wait for a command that never
  comes); in real time a loss shows up as a missed deadline rather than being silently skipped. With
  KEEP_LAST the reliable writer never blocks: it overwrites its oldest unacknowledged sample.
- KEEP_LAST, depth 1000 (1 s at 1 kHz): with KEEP_LAST a reliable writer never blocks but drops a
  sample that is still unacknowledged when its history is full. The writer's depth is what a slow reader
  (a recorder on a loaded 2-core machine) can fall behind without losing samples; with depth 10 a recorder
  lost a third of some topics in lockstep. In lockstep only one sample is in flight, so the depth costs the
  control loop nothing; in real time an observer that fell behind still integrates every sample in order.
- VOLATILE: a node that joins late must not receive old states or commands; a volatile reader also
  matches any writer (a TRANSIENT_LOCAL reader would refuse the default, volatile `ros2 topic pub`).

INPUT_QOS (the control nodes' own subscriptions to those topics): RELIABLE, KEEP_LAST 10, VOLATILE. Ten
periods ride out a scheduling hiccup without dropping samples the observer integrates (each is checked,
and a bad one counted, even when it arrives back to back with its successor). The controller's three inputs
and the plant's and bridge's torque_command are taken newest-only by the executor
(flexlink.ros.executor.newest_only): answering a backlog one sample per wake, a controller stopped for
50 ms never caught up on two loaded cores and its commands stayed beyond the loop's delay margin (the
fault campaign); now it answers the newest stamp its state, estimate and reference share (with the state
alone newest, the other two queues stayed ten samples behind and no stamp matched). Depth-1000 queues
answered 350-630 ms late. Recorders and monitors subscribe with their own deep queues.

CLOCK_QOS (/clock): RELIABLE, KEEP_LAST 1000, VOLATILE. rclpy's TimeSource (use_sim_time) reads it
BEST_EFFORT with depth 1, which a reliable writer matches, and only ever uses the newest time; the writer
keeps as many samples as CONTROL_QOS so that a reliable recorder that lags gets every tick (with depth 1
a reader that lags by one sample loses it).

SUMMARY_QOS (the plant's end-of-run `diagnostics`): RELIABLE, KEEP_LAST 1, TRANSIENT_LOCAL, so a
subscriber that connects after the run ended but while the plant still lives gets the summary.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CONTROL_DEPTH = 1000


def reliable(depth: int, durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> QoSProfile:
    """RELIABLE, KEEP_LAST ``depth``: every flexlink profile is one of these."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


CONTROL_QOS = reliable(CONTROL_DEPTH)
INPUT_QOS = reliable(10)
CLOCK_QOS = reliable(CONTROL_DEPTH)
SUMMARY_QOS = reliable(1, DurabilityPolicy.TRANSIENT_LOCAL)
