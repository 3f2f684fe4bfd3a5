"""Named parameter sets for the ESO and the robust ADRC (read-only; keys are the core's parameter names:
``omega0`` goes to the ESO, the others to :class:`flexlink.control.laws.RobustADRC`).

The paper's sets put b = 1/M_r* of the Table I arm (about 47) far outside [b_min, b_max] = [5e-3, 10],
so assumption A2 (eq. 23) fails for the modelled arm (DESIGN §3); they are kept to reproduce and compare.
DEFAULT is designed for the modelled arm and satisfies A2 and the corrected eq. (26).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Final

PAPER: Final[Mapping[str, float]] = MappingProxyType({
    "omega0": 250.0,
    "Ks": 0.018,
    "epsilon": 1.0,
    "b_min": 5e-3,
    "b_max": 10.0,
    "lam": 0.1,
    "phi": 0.0,
    "kf": 0.0,
})
"""Simulation values of Section 4: omega0 = 250 rad/s (the best of Tables II-III), Ks = 0.018 (Table IV),
epsilon = 1, b_m = 5e-3, b_M = 10, lambda = 0.1 (the f != f_hat, b != b_hat case, Fig. 7 / Table VI)."""

PAPER_EXPERIMENT: Final[Mapping[str, float]] = MappingProxyType({
    "Ks": 0.04,
    "epsilon": 0.8,
    "b_min": 5e-3,
    "b_max": 10.0,
    "lam": 0.2,
    "phi": 0.0,
    "kf": 0.0,
})
"""Experimental values of Section 5 (Quanser FLEXGAGE). The paper does not state omega0 for the rig."""

DEFAULT: Final[Mapping[str, float]] = MappingProxyType({
    "omega0": 250.0,
    "Ks": 40.0,
    "epsilon": 0.0,
    "b_min": 40.0,
    "b_max": 55.0,
    "lam": 40.0,
    "phi": 0.2,
    "kf": 30.0,
})
"""Default set, designed for the modelled Table I arm (derivation in README.md, "Parameter sets"):

- [b_min, b_max] = [40, 55] brackets b = 1/M_r* of the model for payloads Mc in [0, 1] kg with 2 to 4
  modes (46.85 .. 49.7; with a complete modal set M_r* -> I_M, b -> 50), so A2 (eq. 23) holds with
  b_hat = 46.9, beta = 1.17. The link's inertia reaches the hub through f, not through b.
- omega0 = 250 rad/s as in the paper (Tables II-III); lam = 40 1/s puts the sliding-surface pole an
  octave below the observer (omega0/lam ~ 6) and 25 ms under the 5 s move.
- epsilon = 0: the relative bound of A1 is useless near f_hat = 0, so the estimation error is covered by
  the absolute margin instead: Ks must be at least eq26_min_Ks(F) with F the largest |f - f_hat| of the
  default run (about 0.5 rad/s^2: Ks_min ~ 0.5; tests/unit/test_presets.py re-measures it).
- phi = 0.2 rad/s, Ks = 40 rad/s^2: a boundary layer, linear gain Ks/phi = 200 1/s inside it (5 lam), the
  reaching condition of eq. (26) with 80 times its margin outside. The relay (phi = 0, Ks = 1) is stable
  on ideal measurements but not on the SRV02's 4096-count encoder: its effective gain falls with the
  noise on s, and a 20 s default move ends with |q_f1| 0.27 m (issue 9; README "Parameter sets").
- kf = 30 1/s: active damping of the flexible modes (flexlink.control.laws.ModalDamping), for robust ADRC
  and LADRC alike. Without it (the paper's hub-only law, kf = 0) the undamped first mode is pumped and a
  60 s default move ends with q_r MAE 0.30 rad; with kf = 30 every 60 s robust ADRC run (Mc = 0, 0.3,
  1 kg, a payload change) ends with q_r SSE <= 3.2e-5 rad and q_f1 SSE <= 4.5e-5 m, the vibration decaying
  (README "Parameter sets"). kf = 20 leaves 6.6e-5 m at 1 kg; 40 doubles the hub's excursion during the
  move and costs LADRC its delay margin at 1 kg.
"""

PRESETS: Final[Mapping[str, Mapping[str, float]]] = MappingProxyType({
    "default": DEFAULT,
    "paper": PAPER,
    "paper_experiment": PAPER_EXPERIMENT,
})
"""Presets by the name the CLI's ``--preset`` takes."""
