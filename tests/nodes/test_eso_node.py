"""eso node: one estimate per state, stamped like it, equal to the core ESO; bad states rejected; bumpless
retuning through the parameter service."""

from __future__ import annotations

import math
import time

import pytest
from sensor_msgs.msg import JointState

from flexlink.control import ESO, ESO_PARAMS
from flexlink.control.eso import modal_pull
from flexlink.model.arm import TABLE_I, ArmModel
from flexlink.ros.convert import joint_state, to_ns
from flexlink_control.eso_node import GATE_LOCKOUT, SETTLE, EsoNode
from flexlink_msgs.msg import EsoEstimate

NAMES = ["hub", "mode1", "mode2"]
DEFAULTS = {s.name: s.default for s in ESO_PARAMS}
Q_F, DQ_F = [1e-3, 0.0], [0.0, 0.0]  # the modal state every test sample carries


def state(k: int, q_r: float, tau: float) -> JointState:
    return joint_state(k * 1_000_000, NAMES, [q_r, *Q_F], [0.1, *DQ_F], tau)


class CoreEso:
    """The core ESO as the node builds it from its defaults (the default set's pull of mode 1 of its Table I
    model), fed the modal state of the test samples."""

    def __init__(self, x1: float) -> None:
        pull = modal_pull(ArmModel(TABLE_I), DEFAULTS["observer_modes"], DEFAULTS["pull_gain"])
        self.eso = ESO(DEFAULTS["omega0"], DEFAULTS["b0"], DEFAULTS["h"], x1=x1, pull=pull)

    def update(self, q_r: float, tau: float, periods: int = 1) -> tuple[float, float, float]:
        return self.eso.update(q_r, tau, periods, [q_r, *Q_F], [0.1, *DQ_F])

    def retune(self, **values) -> None:
        self.eso.retune(**values)


@pytest.fixture
def eso_graph(ros):
    estimates = ros.recorder(EsoEstimate, "eso/estimate")
    pub = ros.publisher(JointState, "joint_states")
    node = ros.node(EsoNode)
    ros.wait_for(lambda: pub.get_subscription_count() >= 1 and estimates.sub.get_publisher_count() >= 1,
                 what="the eso connected")

    def send(msg: JointState, expect: int) -> EsoEstimate:
        pub.publish(msg)
        ros.wait_for(lambda: len(estimates) >= expect, what=f"estimate {expect}")
        return estimates.snapshot()[expect - 1]

    send.publish = pub.publish
    return node, send, estimates


def test_estimates_are_stamped_like_the_state_and_equal_the_core_eso(eso_graph):
    node, send, _ = eso_graph
    core = CoreEso(x1=0.01)
    for k in range(5):
        msg = state(k, 0.01 + 1e-4 * k, 0.05 * k)
        est = send(msg, k + 1)
        assert to_ns(est.header.stamp) == k * 1_000_000
        assert (est.x1_hat, est.x2_hat, est.f_hat) == core.update(0.01 + 1e-4 * k, 0.05 * k)
        assert (est.omega0, est.b0) == (DEFAULTS["omega0"], DEFAULTS["b0"])


@pytest.mark.parametrize("bad, reason", [
    (lambda m: setattr(m, "name", ["hub", "m1", "m2"]), "joint names"),
    (lambda m: setattr(m, "position", [0.0, 0.0]), "entries"),
    (lambda m: setattr(m, "effort", [0.1]), "entries"),
    (lambda m: setattr(m, "position", [math.nan, 0.0, 0.0]), "non-finite"),
    (lambda m: setattr(m, "effort", [math.inf, 0.0, 0.0]), "non-finite"),
    # an angle that fits the arm (a wrong one is refused before its stamp is judged): the stamp alone is bad
    (lambda m: (setattr(m.header.stamp, "nanosec", 0), setattr(m, "position", [1.5e-3, 0.0, 0.0])),
     "backwards"),
])
def test_bad_joint_states_are_rejected_and_leave_the_estimate_unchanged(ros, eso_graph, bad, reason):
    node, send, estimates = eso_graph
    rosout = ros.rosout()
    core = CoreEso(x1=0.0)
    send(state(0, 0.0, 0.0), 1)
    core.update(0.0, 0.0)
    send(state(1, 1e-3, 0.2), 2)
    core.update(1e-3, 0.2)
    broken = state(2, 5.0, 3.0)
    bad(broken)
    send.publish(broken)  # rejected: no estimate, as the next one shows (one topic, in order)
    est = send(state(3, 2e-3, 0.2), 3)
    assert to_ns(est.header.stamp) == 3_000_000  # no estimate for the rejected state
    # its values were not used, but its period passed: the observer advances two periods from state 1
    assert (est.x1_hat, est.x2_hat, est.f_hat) == core.update(2e-3, 0.2, periods=2)
    assert node.rejected == 1
    warning = ros.wait_for(lambda: [m.msg for m in rosout.snapshot() if m.name == "eso" and m.level >= 30],
                           what="a warning")
    assert reason in warning[0] and "rejected joint_states" in warning[0]


def test_a_repeated_stamp_gets_the_same_estimate_again(eso_graph):
    node, send, _ = eso_graph
    first = send(state(0, 0.01, 0.0), 1)
    again = send(state(0, 0.01, 0.0), 2)
    assert again == first and node.rejected == 0


def test_retuning_omega0_and_b0_is_bumpless_and_acts_at_the_next_sample(ros, eso_graph):
    node, send, _ = eso_graph
    core = CoreEso(x1=0.0)
    for k in range(3):
        send(state(k, 1e-4 * k, 0.1), k + 1)
        core.update(1e-4 * k, 0.1)
    assert ros.set_param("eso", "omega0", 100).successful  # integer for a double: accepted as 100.0
    assert ros.set_param("eso", "b0", 40.0).successful
    core.retune(omega0=100.0, b0=40.0)
    est = send(state(3, 3e-4, 0.1), 4)
    assert (est.omega0, est.b0) == (100.0, 40.0)
    assert (est.x1_hat, est.x2_hat, est.f_hat) == core.update(3e-4, 0.1)  # state kept across the retune
    refused = ros.set_param("eso", "omega0", 0.0)
    assert not refused.successful and "omega0: must be > 0" in refused.reason
    assert not ros.set_param("eso", "h", 2e-3).successful  # fixed at start-up
    assert node.eso.omega0 == 100.0 and ros.get_param("eso", "omega0") == 100.0


def test_a_gap_advances_the_observer_by_the_stamp_difference_and_a_far_future_stamp_is_refused(eso_graph):
    node, send, estimates = eso_graph
    core = CoreEso(x1=0.01)
    send(state(0, 0.01, 0.0), 1)
    core.update(0.01, 0.0)
    est = send(state(3, 0.0102, 0.2), 2)  # samples 1 and 2 never came: three periods in one update
    assert (est.x1_hat, est.x2_hat, est.f_hat) == core.update(0.0102, 0.2, periods=3)
    assert node.gaps == 1
    rejected = node.rejected
    send.publish(state(10_000_000, 0.0103, 0.2))  # 2.8 hours ahead: one bad stamp
    est = send(state(4, 0.0103, 0.2), 3)  # the next good sample is accepted, one period on
    assert node.rejected == rejected + 1 and to_ns(est.header.stamp) == 4 * 1_000_000
    assert (est.x1_hat, est.x2_hat, est.f_hat) == core.update(0.0103, 0.2)


def stall(seconds: float) -> None:
    """The plant's stall itself, the fault this test plays (not synchronisation): its samples stop for
    ``seconds`` of wall time, and the time line takes a jump only after a silence (flexlink.timeline); a
    slower machine makes the silence longer, which changes nothing."""
    time.sleep(seconds)


def test_a_real_gap_is_bridged_once_the_next_sample_follows_it(eso_graph):
    # a starved realtime plant stalled 0.144 s: the sample after the stall is held (it could be a bad stamp),
    # the next one, 1 ms later, shows time moved on, and both are used: the observer crosses the gap with
    # the gap's own discretisation and keeps its state (no restart, no bump)
    node, send, estimates = eso_graph
    core = CoreEso(x1=0.01)
    for k in range(3):
        send(state(k, 0.01 + 1e-4 * k, 0.2), k + 1)
        core.update(0.01 + 1e-4 * k, 0.2)
    stall(0.144)
    send.publish(state(146, 0.03, 0.2))  # 0.144 s after sample 2: held, nothing published yet
    est = send(state(147, 0.0302, 0.2), 5)
    assert [to_ns(e.header.stamp) for e in estimates.snapshot()[-2:]] == [146_000_000, 147_000_000]
    core.update(0.03, 0.2, periods=144)
    assert (est.x1_hat, est.x2_hat, est.f_hat) == core.update(0.0302, 0.2)
    assert node.rejected == 0 and node.eso is not None


def test_a_gap_beyond_the_restart_gap_restarts_the_observer_at_the_measured_angle(eso_graph):
    node, send, _ = eso_graph
    send(state(0, 0.01, 0.2), 1)
    send(state(1, 0.0101, 0.2), 2)
    stall(0.2)  # longer than max_gap: what the time line needs to take a jump for a restart
    send.publish(state(5001, 0.5, 0.0))  # 5 s later: a restarted plant
    est = send(state(5002, 0.5, 0.0), 4)
    restarted = CoreEso(x1=0.5)
    restarted.update(0.5, 0.0)
    assert (est.x1_hat, est.x2_hat, est.f_hat) == restarted.update(0.5, 0.0)


def stamped(ns: int, q_r: float, tau: float) -> JointState:
    return joint_state(ns, NAMES, [q_r, *Q_F], [0.1, *DQ_F], tau)


def test_a_second_arm_s_samples_are_refused_and_ours_go_on_being_used(ros, eso_graph):
    # a second plant on the domain, at rest 0.3 rad away, stamped between our samples: its stamps fit the
    # time line, its angles do not fit the observer's arm
    node, send, estimates = eso_graph
    core = CoreEso(x1=0.0)
    send(state(0, 0.0, 0.1), 1)  # the observer has a state before the second arm appears
    core.update(0.0, 0.1)
    second = ros.publisher(JointState, "joint_states")
    ros.wait_for(lambda: node._state_sub.get_publisher_count() == 2, what="the eso matched it")
    rosout = ros.rosout()
    for k in range(1, 7):
        est = send(state(k, 1e-3 * k, 0.1), k + 1)
        assert (est.x1_hat, est.x2_hat, est.f_hat) == core.update(1e-3 * k, 0.1)
        refused = node.rejected
        second.publish(stamped(k * 1_000_000 + 400_000, 0.3, 0.0))
        ros.wait_for(lambda r=refused: node.rejected == r + 1, what="the second arm's sample refused")
    assert len(estimates) == 7 and node.gaps == 0
    said = ros.wait_for(lambda: [m.msg for m in rosout.snapshot() if "do not fit the observer" in m.msg])
    assert "joint_states has 2 publishers" in said[0]


def test_an_observer_with_no_state_takes_no_sample_while_there_are_two_publishers(ros, eso_graph):
    node, send, estimates = eso_graph
    second = ros.publisher(JointState, "joint_states")
    ros.wait_for(lambda: node._state_sub.get_publisher_count() == 2, what="the eso matched it")
    second.publish(state(0, 0.3, 0.0))  # which arm is ours? nothing tells before the observer has a state
    ros.wait_for(lambda: node.rejected == 1, what="the sample refused")
    ros.helper.destroy_publisher(second)
    ros.wait_for(lambda: node._state_sub.get_publisher_count() == 1, what="the eso saw it gone")
    est = send(state(1, 1e-3, 0.0), 1)  # the first estimate: an observer started at this sample
    assert to_ns(est.header.stamp) == 1_000_000 and len(estimates) == 1
    assert (est.x1_hat, est.x2_hat, est.f_hat) == CoreEso(x1=1e-3).update(1e-3, 0.0)


def test_after_a_lockout_of_unfitting_samples_the_observer_restarts_at_a_confirmed_sample(ros, eso_graph):
    # the observer is the one that is off if nothing fits it for GATE_LOCKOUT samples (e.g. a plant
    # restarted elsewhere within max_gap): it restarts at the first sample the one before it confirms
    node, send, estimates = eso_graph
    send(state(0, 0.0, 0.0), 1)
    # 3 rad away: beyond what the hub can turn (HUB_SPEED_MAX) in the 50 ms since the last sample used
    for k in range(1, GATE_LOCKOUT):  # one at a time (the input queue keeps the newest 10)
        send.publish(state(k, 3.0, 0.0))
        ros.wait_for(lambda k=k: node.rejected == k, what=f"sample {k} refused")
    send.publish(state(GATE_LOCKOUT, 3.0, 0.0))  # it ends the lockout and is the restart's candidate
    ros.wait_for(lambda: node.eso is None, what="the observer restarted")
    est = send(state(GATE_LOCKOUT + 1, 3.0, 0.0), 2)  # it confirms the candidate
    assert node.rejected == GATE_LOCKOUT - 1
    assert to_ns(est.header.stamp) == (GATE_LOCKOUT + 1) * 1_000_000
    assert (est.x1_hat, est.x2_hat, est.f_hat) == CoreEso(x1=3.0).update(3.0, 0.0)  # restarted there


def test_a_hub_already_turning_when_the_observer_starts_is_not_refused_as_another_arm(ros, eso_graph):
    # the observer starts (or restarts, after a gap) at the measured angle with zero rate: a hub turning
    # 15 rad/s (under HUB_SPEED_MAX) is 15 mrad off its first prediction, beyond GATE_MIN; until the rate
    # has converged (SETTLE) a sample is judged by what the hub can turn since the last one
    node, send, estimates = eso_graph
    speed = 15.0
    n = round(2 * SETTLE / (DEFAULTS["omega0"] * DEFAULTS["h"]))  # twice the settling: the rate converged
    for k in range(n):  # one at a time (the input queue keeps the newest 10)
        send.publish(state(k, speed * k * 1e-3, 0.0))
        ros.wait_for(lambda k=k: len(estimates) + node.rejected > k, what=f"sample {k} judged")
    assert node.rejected == 0 and len(estimates) == n
    assert estimates.snapshot()[-1].x2_hat == pytest.approx(speed, rel=0.01)


def test_with_observer_modes_the_estimate_is_the_core_eso_with_the_models_pull(ros):
    """observer_modes (flexlink.control.eso): the node computes the first mode's pull with its model.* arm,
    scaled by pull_gain, and the sample's modal coordinates; its estimates equal the core ESO's with
    modal_pull of that arm, and switching the pull off at run time keeps f_hat continuous."""
    from flexlink.control.eso import modal_pull
    from flexlink.model.arm import TABLE_I, ArmModel

    estimates = ros.recorder(EsoEstimate, "eso/estimate")
    pub = ros.publisher(JointState, "joint_states")
    ros.node(EsoNode, observer_modes=1, pull_gain=1.2, omega0=50.0, **{"model.Mc": 1.0})
    ros.wait_for(lambda: pub.get_subscription_count() >= 1 and estimates.sub.get_publisher_count() >= 1,
                 what="the eso connected")
    pull = modal_pull(ArmModel(TABLE_I.replace(Mc=1.0)), 1, 1.2)
    assert pull[0] != 0.0 and not any(pull[1:])
    core = ESO(50.0, DEFAULTS["b0"], DEFAULTS["h"], x1=0.01, pull=pull)
    for k in range(6):
        q, dq = [0.01 + 1e-4 * k, 1e-3 * math.sin(k), 2e-5 * k], [0.1, 1e-2 * math.cos(k), 0.0]
        pub.publish(joint_state(k * 1_000_000, NAMES, q, dq, 0.05 * k))
        ros.wait_for(lambda n=k + 1: len(estimates) >= n, what=f"estimate {k + 1}")
        est = estimates.snapshot()[k]
        assert (est.x1_hat, est.x2_hat, est.f_hat) == pytest.approx(core.update(q[0], 0.05 * k, 1, q, dq),
                                                                   rel=1e-12, abs=1e-12)
    before = core.state[2]
    assert ros.set_param("eso", "observer_modes", 0).successful
    q, dq = [0.0106, 0.0, 0.0], [0.1, 0.0, 0.0]
    pub.publish(joint_state(6_000_000, NAMES, q, dq, 0.3))
    ros.wait_for(lambda: len(estimates) >= 7, what="the estimate after the switch")
    core.retune(pull=())
    assert core.state[2] == pytest.approx(before, rel=1e-12)  # f_hat continued through the switch
    assert estimates.snapshot()[6].f_hat == pytest.approx(core.update(q[0], 0.3, 1, q, dq)[2], rel=1e-12)


def test_observer_modes_beyond_the_models_modes_is_refused_with_the_reason(ros):
    ros.node(EsoNode)
    result = ros.set_param("eso", "observer_modes", 3)
    assert not result.successful and "has 2 modes" in result.reason
    assert ros.get_param("eso", "observer_modes") == DEFAULTS["observer_modes"]


def test_in_a_container_with_its_plant_the_observer_takes_no_sample_from_another_process(ros):
    # the shipped graphs' layout: the plant (here a node that publishes joint_states) and the eso on one
    # executor. A second plant elsewhere sends samples that fit our arm exactly (the gate would take them):
    # they are refused by the process they come from, and the observer starts even with two publishers
    from rclpy.node import Node

    plant = Node("plant", context=ros.context)
    ours = plant.create_publisher(JointState, "joint_states", 10)
    node = ros.make(EsoNode)
    estimates = ros.recorder(EsoEstimate, "eso/estimate")
    ros.container([plant, node])
    rosout = ros.rosout()
    second = ros.publisher(JointState, "joint_states")
    ros.wait_for(lambda: node._state_sub.get_publisher_count() == 2 and estimates.sub.get_publisher_count()
                 and second.get_subscription_count() >= 1, what="the eso matched both publishers")
    core = CoreEso(x1=0.0)
    for k in range(6):
        refused = node.rejected
        second.publish(stamped(k * 1_000_000 + 400_000 if k else 400_000, 1e-3 * k, 0.5))
        ros.wait_for(lambda r=refused: node.rejected == r + 1, what="the second plant's sample refused")
        ours.publish(state(k, 1e-3 * k, 0.1))
        ros.wait_for(lambda k=k: len(estimates) == k + 1, what=f"estimate {k + 1}")
        est = estimates.snapshot()[k]
        assert to_ns(est.header.stamp) == k * 1_000_000
        assert (est.x1_hat, est.x2_hat, est.f_hat) == core.update(1e-3 * k, 0.1)
    assert node.rejected == 6
    # the warning says what happens here, not the gate's rule for samples from elsewhere
    said = ros.wait_for(lambda: [m.msg for m in rosout.snapshot() if "2 publishers" in m.msg])
    assert "only this process's plant is taken" in said[0]
