"""Identification (flexlink.identify): a rig that is not the model identified from a record of the virtual
board driven in closed loop by a multisine, and the records a fit refuses.

The records here come from the virtual board itself (flexlink.hw.virtual, unpaced: one period per read)
under a hub PD law on the encoder, independent of the graph; tests/ros/test_commissioning.py identifies
from a recorded run of the shipped graph. The rig's differences from the model are the issue's: EI -25 %,
zeta 0.01 instead of 0.03, I_M +15 %, Beq x3, a 20 g payload the model does not have.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from flexlink.cli.identify import graph_values
from flexlink.hw.bridge import CORE_PARAMS
from flexlink.hw.rig import C1_SRV02, C2_SRV02, FLEXGAGE, INCH
from flexlink.hw.virtual import VirtualBoard
from flexlink.identify import report
from flexlink.identify.design import KF_GRID, MIN_MARGIN, PULL_GRID, design
from flexlink.identify.fit import FREE, arm_model, derived, identify
from flexlink.identify.record import IdentifyError, from_status, read_record
from flexlink.identify.subspace import modes_of, subspace_modes
from flexlink.params import validate
from flexlink.trajectory import make_trajectory

H = 1e-3
STEP = 2 * math.pi / 4096
MODEL = validate(CORE_PARAMS, {})  # the bridge's defaults: the FLEXGAGE/SRV02 data-sheet rig
TRUTH = {**MODEL, "EI": 0.75 * MODEL["EI"], "zeta": 0.01, "I_M": 1.15 * MODEL["I_M"], "Beq": 3 * MODEL["Beq"],
         "Mc": 0.02}


def status_columns(truth: dict, seconds: float, amplitude: float = 0.05, seed: int = 0,
                   volts_limit: float = 6.0) -> dict[str, np.ndarray]:
    """What the bridge's status would carry for a closed-loop multisine run on the rig ``truth``: a PD law
    on the encoder (and its filtered difference) with the reference's acceleration fed forward."""
    arm = FLEXGAGE.replace(**{k: truth[k] for k in ("I_M", "L", "rho", "EI", "Mc", "zeta")})
    board = VirtualBoard(arm=arm, period=H, paced=False, Beq=truth["Beq"], gauge_noise=1e-3, seed=seed)
    board.start()
    trajectory = make_trajectory(profile="multisine", amplitude=amplitude, t0=1.0)
    n = int(round(seconds / H))
    cols = {k: np.zeros(n) for k in ("encoder_counts", "gauge_volts", "voltage_applied")}
    saturated = np.zeros(n, bool)
    previous = speed = 0.0
    for k in range(n):
        sample = board.read()
        theta = sample.encoder_counts * STEP
        speed = 0.9 * speed + 0.1 * (theta - previous) / H
        previous = theta
        ref = trajectory.sample(k * H)
        tau = 0.006 * (ref.acceleration + 100.0 * (ref.position - theta) + 20.0 * (ref.velocity - speed))
        volts = (tau + C2_SRV02 * speed) / C1_SRV02
        saturated[k] = abs(volts) > volts_limit
        cols["voltage_applied"][k] = board.write(max(-volts_limit, min(volts_limit, volts)))
        cols["encoder_counts"][k], cols["gauge_volts"][k] = sample.encoder_counts, sample.gauge_volts
    return {**cols, "saturated": saturated, "missed_samples": np.zeros(n, np.int64),
            "_ns": np.arange(n, dtype=np.int64) * 1_000_000}


@pytest.fixture(scope="module")
def identified():
    return identify([from_status("rig", H, status_columns(TRUTH, 20.0))], MODEL)


def test_a_rig_unlike_its_model_is_identified_within_the_goals_and_its_sigmas(identified):
    res, truth = identified, derived(arm_model(TRUTH))
    start = derived(arm_model(MODEL))
    assert abs(start["f1_clamped"] / truth["f1_clamped"] - 1) > 0.5  # the data sheet is far off this rig
    # the goals (issue: mode 1 within 1 %, zeta 0.005, b 3 %, Beq 20 %, gauge gain 2 %)
    assert res.derived["f1_clamped"] == pytest.approx(truth["f1_clamped"], rel=0.01)
    assert res.params["zeta"] == pytest.approx(TRUTH["zeta"], abs=0.005)
    assert res.derived["b"] == pytest.approx(truth["b"], rel=0.03)
    assert res.params["Beq"] == pytest.approx(TRUTH["Beq"], rel=0.2)
    assert res.params["gauge_m_per_volt"] == pytest.approx(INCH, rel=0.02)
    # every true value inside the reported +-3 sigma (the board's noise is seeded: this record is fixed)
    for name in FREE:
        low, high = res.interval(name)
        assert low <= TRUTH[name] <= high, (name, res.params[name], res.sigma[name], TRUTH[name])
    for name, value in truth.items():
        low, high = res.interval(name)
        assert low <= value <= high, (name, res.derived[name], res.sigma[name], value)
    # what is left is the measurement noise: the encoder's quantisation and the gauge's 1 mV
    assert res.hub[0].rms == pytest.approx(STEP / math.sqrt(12), rel=0.1)
    assert res.gauge[0].rms == pytest.approx(1e-3, rel=0.1)
    assert res.chi2 == pytest.approx(1.0, abs=0.01)


@pytest.fixture(scope="module")
def designed(identified):
    graph = graph_values("virtual_robust_adrc")  # the shipped rig graph's gains
    return design(identified, graph["eso"], graph["controller"], report.b_bracket(identified))


def test_the_design_damps_the_first_mode_fastest_of_its_grid_and_is_certified(designed):
    # the certificate on the identified arm (delay 1 sample: the rig's)
    chosen = next(c for c in designed.candidates
                  if (c.pull_gain, c.kf) == (designed.eso["pull_gain"], designed.controller["kf"]))
    assert chosen.kf > 0 and chosen.margin >= MIN_MARGIN
    assert chosen.decay == max(c.decay for c in designed.candidates if c.stable and c.margin >= MIN_MARGIN)
    assert len(designed.candidates) == len(PULL_GRID) * len(KF_GRID)
    assert designed.corners == 2 ** len(FREE) and designed.certified
    assert designed.eso["observer_modes"] == 1
    # on this rig a pull above the identified model's own damps mode 1 faster (design's docstring)
    same_kf = {c.pull_gain: c.decay for c in designed.candidates if c.kf == 30.0}
    assert same_kf[1.0] < same_kf[1.2] < same_kf[1.5]
    # the graph's own set (the data sheet's model, modal damping) holds this rig too
    assert designed.shipped.stable and designed.shipped.margin >= MIN_MARGIN


def test_the_params_file_carries_the_rig_to_the_bridge_and_every_control_node(identified, designed):
    out = report.params_file(identified, designed)
    assert set(out) == {"hardware_bridge", "eso", "controller"}
    bridge = out["hardware_bridge"]["ros__parameters"]
    assert bridge == {k: identified.params[k] for k in FREE}
    for node in ("eso", "controller"):
        values = out[node]["ros__parameters"]
        assert values["model.EI"] == identified.params["EI"] and values["model.Mc"] == identified.params["Mc"]
        assert values["model.L"] == MODEL["L"]  # held, not fitted
    b = identified.derived["b"]
    b_min, b_max = (out["controller"]["ros__parameters"][k] for k in ("b_min", "b_max"))
    assert b_min < b < b_max
    assert out["eso"]["ros__parameters"]["b0"] == pytest.approx(math.sqrt(b_min * b_max))
    assert out["controller"]["ros__parameters"]["kf"] == designed.controller["kf"]
    assert "first clamped mode" in report.text(identified)
    assert report.as_json(identified)["parameters"]["b"]["value"] == b


def test_a_subspace_fit_of_the_same_record_finds_the_identified_models_modes(identified):
    # N4SID knows nothing of the arm: its modes agreeing with the grey box's is an independent check
    rows = report.crosscheck_rows(identified, subspace_modes(identified.records[0]))
    assert len(rows) == 2  # the two modes of the linearised rig, the hub free on its motor
    for ours, theirs in rows:
        assert theirs is not None
        assert theirs.frequency == pytest.approx(ours.frequency, rel=0.02)
        assert theirs.zeta == pytest.approx(ours.zeta, abs=0.02)
    assert "N4SID" in report.crosscheck_text(rows)


def test_the_modes_of_a_sampled_oscillator_are_its_frequency_and_damping():
    wn, zeta, h = 2 * math.pi * 3.0, 0.02, 1e-3
    A = np.array([[0.0, 1.0], [-wn**2, -2 * zeta * wn]])
    (mode,) = modes_of(scipy.linalg.expm(A * h), h)
    assert mode.frequency == pytest.approx(3.0, rel=1e-9) and mode.zeta == pytest.approx(zeta, rel=1e-9)


def test_a_missed_sample_ran_with_the_voltage_held_and_has_no_measurement():
    cols = status_columns(MODEL, 0.02, amplitude=0.0)
    keep = np.r_[0:5, 8:20]  # the bridge read samples 5-7 too late: its status skips them
    cols = {k: v[keep] for k, v in cols.items()}
    cols["missed_samples"] = np.where(np.arange(keep.size) >= 5, 3, 0)
    cols["voltage_applied"] = np.arange(keep.size, dtype=float)
    record = from_status("gap", H, cols)
    assert record.volts.size == 20 and list(np.flatnonzero(~record.measured)) == [5, 6, 7]
    assert list(record.volts[4:9]) == [4.0, 4.0, 4.0, 4.0, 5.0]  # held from sample 4 until sample 8
    assert np.isnan(record.counts[5:8]).all() and np.isfinite(record.counts[8])


def test_a_status_slower_than_the_board_is_refused():
    cols = status_columns(MODEL, 0.05, amplitude=0.0)
    cols["_ns"] = cols["_ns"] * 4  # publish_every 4: the voltage between statuses is unknown
    with pytest.raises(IdentifyError, match="publish_every 1"):
        from_status("slow", H, cols)


def _refused(cols: dict, match: str) -> None:
    with pytest.raises(IdentifyError, match=match):
        identify([from_status("bad", H, cols)], MODEL)


def test_a_record_too_short_is_refused():
    _refused(status_columns(TRUTH, 5.0), "at least 10 s")


def test_a_record_without_excitation_is_refused():
    _refused(status_columns(TRUTH, 12.0, amplitude=0.0), "no excitation")


def test_a_saturated_record_is_refused():
    _refused(status_columns(TRUTH, 12.0, volts_limit=0.05), "saturated")


def test_a_record_of_another_arm_is_refused():
    # a beam half as long again: no EI, zeta, I_M, payload or Beq makes the 0.419 m model behave like it
    other = {**TRUTH, "L": 0.65}
    assert derived(arm_model(other))["f1_clamped"] < 0.5 * derived(arm_model(TRUTH))["f1_clamped"]
    with pytest.raises(IdentifyError, match="does not describe|end of its range"):
        identify([from_status("other", H, status_columns(other, 12.0))], MODEL)


def test_a_simulated_plants_bag_has_no_rig_record():
    with pytest.raises(IdentifyError, match="hardware_bridge/status"):
        read_record("bags/reference", H)
