"""controller node: one command per stamp from inputs with the same stamp, equal to the core law; stale
input commands zero torque and says so; laws switch at run time; refused changes leave it unchanged."""

from __future__ import annotations

import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from flexlink.control.laws import make_law
from flexlink.control.state_observer import StateObserver
from flexlink.model.arm import TABLE_I, ArmModel
from flexlink.ros.convert import eso_estimate, joint_state, reference, to_ns, to_time
from flexlink.ros.qos import CLOCK_QOS
from flexlink.trajectory import RefSample
from flexlink_control.controller_node import ControllerNode
from flexlink_msgs.msg import ControllerStatus, EsoEstimate, Reference

MS = 1_000_000
REF = RefSample(0.1, 0.2, 0.3)
EST = (0.09, 0.18, -0.5)
Q, DQ = [0.09, 1e-3, -1e-4], [0.18, 0.01, 0.0]


class Inputs:
    """Publishers of the controller's inputs and recorders of its outputs."""

    def __init__(self, ros) -> None:
        self.ros = ros
        self.clock = ros.publisher(Clock, "/clock", CLOCK_QOS)
        self.est = ros.publisher(EsoEstimate, "eso/estimate")
        self.ref = ros.publisher(Reference, "reference")
        self.js = ros.publisher(JointState, "joint_states")
        self.cmd = ros.recorder(Float64, "torque_command")
        self.status = ros.recorder(ControllerStatus, "controller/status")

    def connect(self, node) -> None:
        self.ros.wait_for(lambda: all(p.get_subscription_count() >= 1 for p in (self.est, self.ref, self.js))
                          and self.cmd.sub.get_publisher_count() >= 1
                          and self.status.sub.get_publisher_count() >= 1, what="the controller connected")

    def send(self, ns: int, est=EST, ref=REF, js=True, clock=True) -> None:
        if clock:
            self.clock.publish(Clock(clock=to_time(ns)))
        if js:
            self.js.publish(joint_state(ns, ["hub", "mode1", "mode2"], Q, DQ, 0.0))
        if est is not None:
            self.est.publish(eso_estimate(ns, est, 250.0, 46.9))
        if ref is not None:
            self.ref.publish(reference(ns, ref))

    def status_number(self, n: int) -> ControllerStatus:
        self.ros.wait_for(lambda: len(self.status) >= n and len(self.cmd) >= n, what=f"command {n}")
        return self.status.snapshot()[n - 1]


@pytest.fixture
def ctl(ros):
    io = Inputs(ros)
    node = ros.node(ControllerNode, use_sim_time=True, kf=0.0)  # hub-only: the node's pairing and switching
    io.connect(node)
    return node, io


def test_one_command_per_stamp_from_inputs_with_that_stamp_equal_to_the_core_law(ctl):
    node, io = ctl
    io.send(5 * MS, ref=None)  # estimate without its reference: no command yet
    io.send(4 * MS, est=None, js=False, clock=False)  # an older reference does not pair with it
    io.send(5 * MS, est=None, js=False, clock=False)
    status = io.status_number(1)
    expected = make_law("robust_adrc", kf=0.0).compute(REF, EST)
    assert to_ns(status.header.stamp) == 5 * MS
    assert (status.law, status.s, status.u0, status.tau_unsaturated, status.tau, status.saturated,
            status.lyapunov, status.stale) == (
        expected.law, expected.s, expected.u0, expected.tau_unsaturated, expected.tau, expected.saturated,
        expected.lyapunov, False)
    assert io.cmd.snapshot()[0].data == expected.tau
    io.send(5 * MS)  # the same stamp again: no second command
    io.send(6 * MS)
    assert to_ns(io.status_number(2).header.stamp) == 6 * MS
    assert len(io.cmd) == 2


def test_stale_input_commands_zero_torque_and_is_flagged_until_fresh_inputs_return(ros, ctl):
    node, io = ctl
    rosout = ros.rosout()
    io.send(1000 * MS)
    assert not io.status_number(1).stale
    io.send(1100 * MS, est=None, ref=None)  # only the state arrives, 100 ms later (stale_timeout 50 ms)
    stale = io.status_number(2)
    assert stale.stale and stale.tau == 0.0 and to_ns(stale.header.stamp) == 1100 * MS
    assert io.cmd.snapshot()[1].data == 0.0
    warning = ros.wait_for(lambda: [m.msg for m in rosout.snapshot() if "stale input" in m.msg])
    assert "estimate is 0.100 s old" in warning[0] and "reference is 0.100 s old" in warning[0]
    io.send(1101 * MS, js=False)
    fresh = io.status_number(3)
    # 101 ms without a command: the law rejoins the reference from the estimated hub state
    # (flexlink.control.rejoin), so its reference is, at this first sample, the estimate's angle and rate
    rejoin = RefSample(EST[0], EST[1], REF[2])
    assert not fresh.stale and fresh.tau == make_law("robust_adrc", kf=0.0).compute(rejoin, EST).tau
    io.send(1102 * MS)
    assert not io.status_number(4).stale
    assert node.stale_count == 1


def test_a_stream_of_stale_samples_is_said_once_a_second_without_rclpys_caller_lookup(ctl, monkeypatch):
    """Every stale sample is answered with zero torque; its warning is said once per throttle period, and no
    call walks the stack as rclpy's logger does (flexlink.ros.log: about 1 ms a call, which starved a rig
    that had fallen behind)."""
    import time

    import rclpy.impl.rcutils_logger as rcutils_logger

    looked_up = []
    monkeypatch.setattr(rcutils_logger, "CallerId", lambda *a: looked_up.append(a))
    node, io = ctl
    io.send(1000 * MS)
    io.status_number(1)
    said, start = node.log.calls, time.monotonic()
    for k in range(1, 31):
        io.send((1060 + k) * MS, est=None, ref=None)  # states alone, 61-90 ms on (stale_timeout 50 ms)
        assert io.status_number(1 + k).stale
    assert 1 <= node.log.calls - said <= 1 + int(time.monotonic() - start)  # throttle 1 s
    assert node.stale_count == 30 and looked_up == []


def test_a_stale_reference_alone_stops_the_hub_smoothly_and_holds_it_until_references_resume(ros, ctl):
    # the trajectory stopped mid-move while the estimate and the state keep coming: zero torque would let
    # the hub coast (2.2 rad in a 5 s stop); the law stops it instead, from the angle and rate it acts on, to
    # rest at q + dq T / 2 in rejoin_time T, holds it there, and rejoins the reference when it resumes
    from flexlink.control.rejoin import Rejoin

    node, io = ctl
    rosout = ros.rosout()
    law = make_law("robust_adrc", kf=0.0)
    io.send(1000 * MS)
    assert not io.status_number(1).stale
    # no reference after 1000 ms (stale_timeout 50 ms); one sample at a time (the inputs are newest-only)
    for k in range(1060, 1071):
        io.send(k * MS, ref=None)
        if k > 1060:
            io.ros.wait_for(lambda k=k: to_ns(io.status.snapshot()[-1].header.stamp) == k * MS,
                            what=f"the hold's command of {k} ms")
    held = io.status.snapshot()[1:]
    start = to_ns(held[0].header.stamp)
    assert start in (1060 * MS, 1061 * MS)  # the state whose reference is 60 ms old, or the next with both
    T = node.p["rejoin_time"]
    hold = RefSample(EST[0] + EST[1] * T / 2.0, 0.0, 0.0)
    stop = Rejoin(T)
    stop.start(start, EST[0], EST[1], hold)
    assert all(s.stale for s in held) and [to_ns(s.header.stamp) for s in held] == list(
        range(start, 1071 * MS, MS))
    assert [s.tau for s in held] == [law.compute(stop(to_ns(s.header.stamp), hold), EST).tau for s in held]
    assert held[0].tau != 0.0 and node.stale_count == 1
    # references resume: rejoined from the hub's angle and rate, not met at once; the state's stamp may be
    # held once more, if its estimate comes before its reference (as in realtime, a hop later)
    for k in (1071, 1072):
        io.send(k * MS)
        io.ros.wait_for(lambda k=k: to_ns(io.status.snapshot()[-1].header.stamp) == k * MS,
                        what=f"{k} ms answered")
    back = [s for s in io.status.snapshot()[len(held) + 1:] if not s.stale]
    resumed = to_ns(back[0].header.stamp)
    assert resumed in (1071 * MS, 1072 * MS) and to_ns(back[-1].header.stamp) == 1072 * MS
    rejoin = Rejoin(T)
    rejoin.start(resumed, EST[0], EST[1], REF)
    assert [s.tau for s in back] == [law.compute(rejoin(to_ns(s.header.stamp), REF), EST).tau for s in back]
    said = ros.wait_for(lambda: [m.msg for m in rosout.snapshot() if "reference resumed" in m.msg])
    assert "rejoining it from" in said[0]
    assert [m.msg for m in rosout.snapshot() if "holding it until references resume" in m.msg]


@pytest.mark.parametrize("state_ns", [1_797_354_588 * 10**9, 1 * MS])  # state on system time, or the others
def test_inputs_from_different_clocks_are_named_a_clock_domain_mismatch(ros, ctl, state_ns):
    """A node on system time next to a lockstep plant: stamps decades apart, not a late input."""
    node, io = ctl
    rosout = ros.rosout()
    other = 1_797_354_588 * 10**9 if state_ns == 1 * MS else 2 * MS
    io.send(other, js=False, clock=False)  # estimate and reference on one clock: a command
    assert not io.status_number(1).stale
    io.send(state_ns, est=None, ref=None, clock=False)  # the state on the other
    status = io.status_number(2)
    assert status.stale and status.tau == 0.0 and to_ns(status.header.stamp) == state_ns
    error = ros.wait_for(lambda: [m.msg for m in rosout.snapshot() if "clock-domain mismatch" in m.msg])
    assert "use_sim_time:=true" in error[0] and node.clock_mismatches == 1 and node.stale_count == 0


def test_law_switch_hands_the_torque_over_without_a_step(ros, ctl):
    node, io = ctl
    assert ros.set_param("controller", "switch_samples", 4).successful
    io.send(1 * MS)
    before = io.status_number(1)
    assert ros.set_param("controller", "law", "ladrc").successful
    io.send(2 * MS)
    first = io.status_number(2)
    target = make_law("ladrc", kf=0.0).compute(REF, EST).tau
    assert first.law == "ladrc"
    assert first.tau == pytest.approx(before.tau + 0.25 * (target - before.tau), rel=1e-12)


def test_a_gain_retuned_during_a_hand_over_changes_the_new_law_and_the_hand_over_goes_on(ros, ctl):
    """Gains are set in place: rebuilding the law at every set cost the executor's thread and ended a
    hand-over under way with a step to the new law."""
    node, io = ctl
    assert ros.set_param("controller", "switch_samples", 4).successful
    io.send(1 * MS)
    old = io.status_number(1).tau
    assert ros.set_param("controller", "law", "ladrc").successful
    io.send(2 * MS)
    io.status_number(2)
    assert ros.set_param("controller", "omega_c", 60).successful
    io.send(3 * MS)
    new = make_law("ladrc", omega_c=60.0, kf=0.0).compute(REF, EST).tau
    assert io.status_number(3).tau == pytest.approx(0.5 * old + 0.5 * new, rel=1e-12)


def test_law_switches_at_run_time_from_the_current_parameters(ros, ctl):
    node, io = ctl
    assert ros.set_param("controller", "switch_samples", 1).successful  # outright, to check each law's torque
    assert ros.set_param("controller", "omega_c", 60).successful
    assert ros.set_param("controller", "law", "ladrc").successful
    io.send(1 * MS)
    status = io.status_number(1)
    assert status.law == "ladrc"
    assert status.tau == make_law("ladrc", omega_c=60.0, kf=0.0).compute(REF, EST).tau
    assert ros.set_param("controller", "law", "computed_torque").successful
    io.send(2 * MS)
    status = io.status_number(2)
    # computed torque acts on its own state observer, started at this first sample: the measured hub
    # angle, modes and rates 0 (not the sample's q_f and rates, which a rig does not measure)
    model = ArmModel(TABLE_I)
    q, dq = StateObserver(model, 1e-3).update(Q[0], 0.0)
    assert q[0] == Q[0] and not q[1:].any() and not dq.any()
    expected = make_law("computed_torque", hub_dynamics=model.hub_dynamics).compute(REF, EST, q, dq)
    assert status.law == "computed_torque" and status.tau == pytest.approx(expected.tau, rel=1e-12)


def test_lambda_is_the_core_lam_and_retuned_gains_act_at_the_next_sample(ros, ctl):
    node, io = ctl
    io.send(1 * MS)
    before = io.status_number(1)
    assert ros.set_param("controller", "lambda", 20).successful  # integer for a double
    assert ros.set_param("controller", "Ks", 1).successful
    io.send(2 * MS)
    after = io.status_number(2)
    assert before.tau == make_law("robust_adrc", kf=0.0).compute(REF, EST).tau
    assert after.tau == make_law("robust_adrc", lam=20.0, Ks=1.0, kf=0.0).compute(REF, EST).tau
    assert ros.get_param("controller", "lambda") == 20.0


@pytest.mark.parametrize("name, value, reason", [
    ("Ks", -1.0, "out of range"),
    ("Ks", float("nan"), "out of range"),
    ("lambda", 0.0, "lambda: must be > 0"),
    ("b_min", 60.0, "b_min must be <= b_max"),
    ("law", "pid", "'pid' is not one of robust_adrc, ladrc, computed_torque"),
    ("Ks", "fast", "Ks: expected a number"),
    ("Ks", "nan", "got 'nan' (YAML spells them .nan and .inf"),  # `param set controller Ks nan`: a string
    ("q0", 1.0, "undeclared"),  # a trajectory parameter: rclpy refuses (its message omits the name)
])
def test_refused_changes_say_why_and_change_nothing(ros, ctl, name, value, reason):
    node, io = ctl
    law_before, params_before = node.law, dict(node.p)
    result = ros.set_param("controller", name, value)
    assert not result.successful and reason in result.reason
    assert node.law is law_before and dict(node.p) == params_before
    io.send(1 * MS)
    assert io.status_number(1).tau == make_law("robust_adrc", kf=0.0).compute(REF, EST).tau


def test_both_ends_of_the_gain_band_change_together_atomically(ros, ctl):
    node, io = ctl
    assert not ros.set_param("controller", "b_min", 60.0).successful  # 60 > b_max = 55 on its own
    assert ros.set_params_atomically("controller", b_min=60.0, b_max=70.0).successful
    assert (node.law.params["b_min"], node.law.params["b_max"]) == (60.0, 70.0)


def test_with_kf_the_law_pairs_the_state_too_and_uses_its_modal_coordinates(ros):
    io = Inputs(ros)
    node = ros.node(ControllerNode, use_sim_time=True, kf=20.0)
    io.connect(node)
    io.send(5 * MS, js=False)  # estimate and reference alone: kf > 0 needs the state of that stamp
    io.send(5 * MS, est=None, ref=None)
    status = io.status_number(1)
    model = ArmModel(TABLE_I)
    expected = make_law("robust_adrc", kf=20.0, coupling=model.coupling).compute(REF, EST, Q, DQ)
    assert to_ns(status.header.stamp) == 5 * MS and status.tau == expected.tau and status.s == expected.s
    assert status.tau != make_law("robust_adrc", kf=0.0).compute(REF, EST).tau


def test_with_kf_a_state_already_followed_by_the_next_still_meets_its_estimate_and_reference(ros):
    """One process per node: the state of stamp k comes straight from the plant and the estimate and
    reference of k a hop later, so once that hop takes more than a period the state of k + 1 is there first.
    Matching the newest of each input only, no stamp ever had all three and the controller answered about 1
    sample in 5 (the fault campaign, a busy core): k is answered from the state of k, and k + 1 after it."""
    io = Inputs(ros)
    node = ros.node(ControllerNode, use_sim_time=True, kf=20.0)
    io.connect(node)
    model = ArmModel(TABLE_I)
    law = make_law("robust_adrc", kf=20.0, coupling=model.coupling)
    q_next = [0.095, -2e-3, 1e-4]
    io.send(5 * MS, est=None, ref=None)
    io.ros.wait_for(lambda: (node._inputs["joint_states"] or (0,))[0] == 5 * MS, what="state 5 taken")
    io.js.publish(joint_state(6 * MS, ["hub", "mode1", "mode2"], q_next, DQ, 0.0))  # the next state first
    io.ros.wait_for(lambda: (node._inputs["joint_states"] or (0,))[0] == 6 * MS, what="state 6 taken")
    io.send(5 * MS, js=False, clock=False)  # then the estimate and reference of stamp 5
    status = io.status_number(1)
    assert to_ns(status.header.stamp) == 5 * MS and not status.stale
    assert status.tau == law.compute(REF, EST, Q, DQ).tau  # the modal state of stamp 5, not of 6
    io.send(6 * MS, js=False, clock=False)
    status = io.status_number(2)
    assert to_ns(status.header.stamp) == 6 * MS and status.tau == law.compute(REF, EST, q_next, DQ).tau
    assert len(io.cmd) == 2 and node.stale_count == 0


def test_one_state_stamped_an_hour_ahead_costs_no_command_after_it(ctl):
    """A foreign publisher's joint_states (and a reference) stamped an hour ahead: refused on the node's
    time line (flexlink.timeline), so the next samples are answered by the law, not with zero torque (it
    took the far stamp as "now" and every later input as an hour stale, for the rest of the run)."""
    node, io = ctl
    expected = make_law("robust_adrc", kf=0.0).compute(REF, EST)
    io.send(1 * MS)
    assert io.status_number(1).tau == expected.tau
    hour = 3_600_000 * MS
    io.send(hour, est=None)  # the hostile state and a reference answering it
    io.ros.wait_for(lambda: node.rejected >= 1, what="the far reference refused")  # the state is held
    answered = []
    for k in range(2, 6):
        io.send(k * MS)
        answered.append(io.status_number(k))
    assert [to_ns(s.header.stamp) for s in answered] == [k * MS for k in range(2, 6)]
    assert all(s.tau == expected.tau and not s.stale for s in answered)
    assert node.rejected >= 2 and node.stale_count == 0  # the state and its reference, nothing stale


def test_a_reference_stamped_before_the_one_held_is_refused_and_every_sample_is_answered(ctl):
    """A second trajectory's reference that arrives late (stamped before the one the controller holds) used
    to replace it: the sample's inputs then never had one stamp, and a lockstep plant waited for its
    command for good (the fault campaign's second trajectory in lockstep)."""
    node, io = ctl
    expected = make_law("robust_adrc", kf=0.0).compute(REF, EST)
    io.send(1 * MS)
    assert io.status_number(1).tau == expected.tau
    io.send(2 * MS, est=None)  # the state and reference of t = 2 ms ...
    # taken (newest-only inputs: queued together, the late one would supersede it unseen)
    io.ros.wait_for(lambda: (node._inputs["reference"] or (0,))[0] == 2 * MS, what="reference 2 taken")
    io.send(1 * MS, est=None, js=False, clock=False, ref=RefSample(-0.3, 0.0, 0.0))  # ... a late foreign one
    io.ros.wait_for(lambda: node.rejected >= 1, what="the late reference refused")
    io.send(2 * MS, ref=None, js=False, clock=False)  # ... then the estimate of t = 2 ms: answered
    answered = [io.status_number(2)]
    io.send(3 * MS)
    answered.append(io.status_number(3))
    assert [to_ns(s.header.stamp) for s in answered] == [2 * MS, 3 * MS]
    assert all(s.tau == expected.tau and not s.stale for s in answered)
    io.send(3 * MS, est=None, js=False, clock=False)  # a re-send of the held one: ignored, not refused
    io.send(4 * MS)
    assert to_ns(io.status_number(4).header.stamp) == 4 * MS and node.rejected == 1
