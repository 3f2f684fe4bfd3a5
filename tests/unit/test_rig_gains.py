"""The shipped virtual rig graph's gains (flexlink_hw/graphs/virtual_robust_adrc.yaml): its ESO computes the
first mode's pull along the FLEXGAGE data sheet and its law damps the modes, which the certificate
(flexlink.control.stability, one sample of delay as on the rig) finds stable on rigs that differ from the
data sheet as a real one may, where the paper's ESO under a hub-only law is not.

The box of rigs: EI -25 % / +25 %, zeta 0.01 (a third of the data sheet's 0.03), I_M -15 % / +15 %, a
payload of 0 or 50 g: its corners, and the issue 20 example rig inside it (EI -25 %, zeta 0.01, I_M +15 %,
20 g), on which tests/ros/test_commissioning.py runs.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, replace

import pytest

from flexlink.cli.identify import graph_values
from flexlink.hw.rig import FLEXGAGE
from flexlink.identify.design import ESO_NAMES, LAW_NAMES, MIN_MARGIN, certify_gains
from flexlink.model.arm import ARM_PARAMS

GRAPH = graph_values("virtual_robust_adrc")
ESO = {k: GRAPH["eso"][k] for k in ESO_NAMES if k in GRAPH["eso"]}
LAW = {k: GRAPH["controller"][k] for k in LAW_NAMES if k in GRAPH["controller"]}
DATA_SHEET = asdict(FLEXGAGE)
COUNTS = 4096
# the set this graph shipped before: the paper's ESO (no modes' pull) and a hub-only law
HUB_ONLY = ({**ESO, "observer_modes": 0, "pull_gain": 1.0}, {**LAW, "kf": 0.0})


def _rig(EI: float, zeta: float, I_M: float, Mc: float) -> dict:
    return asdict(replace(FLEXGAGE, EI=EI * FLEXGAGE.EI, zeta=zeta, I_M=I_M * FLEXGAGE.I_M, Mc=Mc))


CORNERS = [_rig(*c) for c in itertools.product((0.75, 1.25), (0.01,), (0.85, 1.15), (0.0, 0.05))]
EXAMPLE_RIG = _rig(0.75, 0.01, 1.15, 0.02)


@pytest.mark.parametrize("node", ["eso", "controller"])
def test_the_eso_and_the_controller_believe_the_flexgage_data_sheet(node):
    values = GRAPH[node]
    model = {s.name: values.get(f"model.{s.name}", s.default) for s in ARM_PARAMS}
    assert model == pytest.approx(DATA_SHEET)  # what the virtual board emulates, and a real rig's start


def test_the_shipped_set_uses_the_modes_pull_and_modal_damping():
    assert ESO["observer_modes"] == 1 and ESO["pull_gain"] > 1.0 and LAW["kf"] > 0.0


def test_the_shipped_set_is_certified_on_the_data_sheet_rig_and_damps_mode_1_faster_than_hub_only():
    shipped = certify_gains(DATA_SHEET, DATA_SHEET, ESO, LAW, COUNTS)
    hub_only = certify_gains(DATA_SHEET, DATA_SHEET, *HUB_ONLY, COUNTS)
    assert shipped.stable and shipped.margin >= MIN_MARGIN
    # the hub-only loop's slowest pole is the first mode at about the link's own damping
    # (zeta omega_1 = 0.03 x 2 pi x 3.5 Hz = 0.66 1/s); the modal damping makes it decay several times faster
    assert hub_only.stable and hub_only.decay == pytest.approx(0.03 * 2 * 3.14159 * 3.5, rel=0.15)
    assert shipped.decay > 4 * hub_only.decay


@pytest.mark.parametrize("rig", [*CORNERS, EXAMPLE_RIG], ids=[*map(str, range(len(CORNERS))), "example"])
def test_the_shipped_set_holds_every_rig_of_the_box(rig):
    c = certify_gains(rig, DATA_SHEET, ESO, LAW, COUNTS)
    assert c.stable and c.margin >= MIN_MARGIN and c.decay > 0.5, c


def test_the_hub_only_set_loses_the_example_rig():
    c = certify_gains(EXAMPLE_RIG, DATA_SHEET, *HUB_ONLY, COUNTS)
    assert not c.stable and c.decay < 0
