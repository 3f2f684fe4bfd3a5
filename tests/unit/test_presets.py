"""The shipped parameter sets against assumptions A1-A2 and the corrected eq. (26) on the modelled arm."""

from __future__ import annotations

import numpy as np
import pytest

from flexlink.control import DEFAULT, PAPER, beta, eq26_min_Ks, satisfies_a2
from flexlink.model import TABLE_I, ArmModel
from flexlink.sim import run

# the payload range and model orders the default set is designed for (presets.DEFAULT docstring)
PAYLOADS = (0.0, 0.3, 0.6, 1.0)
MODES = (2, 3, 4)


def _b_values() -> list[float]:
    return [ArmModel(TABLE_I.replace(Mc=mc, modes=n)).b for mc in PAYLOADS for n in MODES]


def test_default_band_contains_b_for_the_design_payload_range():
    bs = _b_values()
    assert all(satisfies_a2(b, DEFAULT["b_min"], DEFAULT["b_max"]) for b in bs)
    # ... and the limit of a complete modal set, b -> 1/I_M (the link inertia leaves M_r*)
    assert satisfies_a2(1.0 / TABLE_I.I_M, DEFAULT["b_min"], DEFAULT["b_max"])
    assert beta(DEFAULT["b_min"], DEFAULT["b_max"]) < 1.2


def test_paper_band_does_not_contain_b_of_table_i():
    assert not any(satisfies_a2(b, PAPER["b_min"], PAPER["b_max"]) for b in _b_values())
    assert min(_b_values()) > 4 * PAPER["b_max"]


def test_default_Ks_satisfies_the_corrected_eq26_with_the_measured_estimation_error():
    r = run("robust_adrc")
    F = float(np.max(np.abs(r.est[:, 2] - r.f_true)))  # largest |f - f_hat| along the default run
    bs = _b_values()
    band = (DEFAULT["b_min"], DEFAULT["b_max"])
    required = eq26_min_Ks(F, U=0.0, b_min=band[0], b_max=band[1], b_range=(min(bs), max(bs)))
    assert DEFAULT["Ks"] >= 1.5 * required


@pytest.mark.parametrize(("phi", "Ks", "band"), [(0.0, 1.0, 2e-3), (DEFAULT["phi"], DEFAULT["Ks"], None)])
def test_lyapunov_function_decreases_until_the_sliding_surface_is_reached(phi, Ks, band):
    # Start 0.05 rad off the reference, so s(0) = -lam * 0.05 = -2 rad/s. With (26) satisfied,
    # s ds/dt <= -(Ks/beta)|s| outside the boundary layer: V = s^2/2 falls at every sample until |s| enters
    # it (phi > 0) or the O(h) switching band of the relay (phi = 0: a few h k), no later than
    # beta |s(0)| / Ks. The relay on the paper's ESO (250 rad/s): (26) needs |f - f_hat| within Ks's margin,
    # and the default set's observer (50 rad/s, the modes' pull) lags the reach by up to 2.8 rad/s^2, beyond
    # a relay of 1 (the boundary layer's Ks = 10 covers it)
    eso = {"omega0": 250.0, "observer_modes": 0} if phi == 0.0 else {}
    r = run("robust_adrc", duration=4.0, q0=0.05, phi=phi, Ks=Ks, **eso)
    V = 0.5 * r.s**2
    assert r.s[0] == pytest.approx(-DEFAULT["lam"] * 0.05)
    reached = int(np.argmax(np.abs(r.s) < (band or phi)))
    assert reached > 0
    assert np.all(np.diff(V[: reached + 1]) < 0)
    bound = beta(DEFAULT["b_min"], DEFAULT["b_max"]) * abs(r.s[0]) / Ks
    assert r.t[reached] <= bound


@pytest.mark.parametrize("Mc", [0.0, 1.0])
def test_default_set_tracks_across_the_payload_range(Mc):
    # the hub yields to damp the link (kf = 30): up to 6.0 mrad during the move at 1 kg; at 1 kg the link
    # still rings, decaying, 5 s after the move (the 60 s runs are in README)
    m = run("robust_adrc", Mc=Mc).metrics()["q_r"]
    assert m["MAE"] < 8e-3 and m["SSE"] < 2e-3  # measured 6.0e-3, 1.4e-3 at 1 kg
