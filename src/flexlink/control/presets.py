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
    "observer_modes": 0,
    "pull_gain": 1.0,
    "Ks": 0.018,
    "epsilon": 1.0,
    "b_min": 5e-3,
    "b_max": 10.0,
    "lam": 0.1,
    "phi": 0.0,
    "kf": 0.0,
})
"""Simulation values of Section 4: omega0 = 250 rad/s (the best of Tables II-III), Ks = 0.018 (Table IV),
epsilon = 1, b_m = 5e-3, b_M = 10, lambda = 0.1 (the f != f_hat, b != b_hat case, Fig. 7 / Table VI); the
paper's ESO (no modes' pull)."""

PAPER_EXPERIMENT: Final[Mapping[str, float]] = MappingProxyType({
    "omega0": 250.0,
    "observer_modes": 0,
    "pull_gain": 1.0,
    "Ks": 0.04,
    "epsilon": 0.8,
    "b_min": 5e-3,
    "b_max": 10.0,
    "lam": 0.2,
    "phi": 0.0,
    "kf": 0.0,
})
"""Experimental values of Section 5 (Quanser FLEXGAGE), on the paper's ESO. The paper does not state omega0
for the rig: its Section 4 value, 250 rad/s."""

DEFAULT: Final[Mapping[str, float]] = MappingProxyType({
    "omega0": 50.0,
    "observer_modes": 1,
    "pull_gain": 1.2,
    "Ks": 10.0,
    "epsilon": 0.0,
    "b_min": 40.0,
    "b_max": 55.0,
    "lam": 40.0,
    "phi": 0.2,
    "kf": 30.0,
})
"""Default set, designed for the modelled Table I arm (derivation in docs/parameters.md):

- [b_min, b_max] = [40, 55] brackets b = 1/M_r* of the model for payloads Mc in [0, 1] kg with 2 to 4
  modes (46.85 .. 49.7; with a complete modal set M_r* -> I_M, b -> 50), so A2 (eq. 23) holds with
  b_hat = 46.9, beta = 1.17. The link's inertia reaches the hub through f, not through b.
- observer_modes = 1, omega0 = 50 rad/s, pull_gain = 1.2: the ESO computes the first mode's pull on the hub
  from the measured modal state (flexlink.control.eso.modal_pull) and estimates only the rest in f, so its
  bandwidth can be a fifth of the paper's 250 rad/s (Tables II-III), which differentiated the SRV02
  encoder's quantisation into 0.50 N m of torque change per sample (issue 19; 0.008 N m now). The pull is
  designed for a link 20 % stiffer than the model (pull_gain): with the model's own pull the loop loses
  mode 1 to such a link; with 1.2 it is stable from EI -20 % to +20 %, Mc 0 to 1 kg and I_M +-20 % with a
  delay margin of 9-10 samples (flexlink stability; the paper's ESO at 250 rad/s: 2-4).
- lam = 40 1/s: the sliding-surface pole 25 ms under the 5 s move.
- epsilon = 0: the relative bound of A1 is useless near f_hat = 0, so the estimation error is covered by
  the absolute margin instead: Ks must be at least eq26_min_Ks(F) with F the largest |f - f_hat| of the
  default run (about 0.14 rad/s^2 with the modes' pull, 0.5 without; tests/unit/test_presets.py
  re-measures it).
- phi = 0.2 rad/s, Ks = 10 rad/s^2: a boundary layer, linear gain Ks/phi = 50 1/s inside it, the reaching
  condition of eq. (26) with a wide margin outside; Ks = 40 (200 1/s, the set before the modes' pull)
  predicts 3 times the encoder noise in the torque (0.031 against 0.0105 N m per sample) and halves the
  delay margin (4 samples against 9) for the same tracking (0.87 against 0.86 mrad on 4096 counts). The
  relay (phi = 0, Ks = 1) on the paper's ESO is stable on ideal measurements but not on the SRV02's
  4096-count encoder: its effective gain falls with the noise on s, and a 20 s default move ends with
  |q_f1| 0.27 m (issue 9; docs/parameters.md).
- kf = 30 1/s: active damping of the flexible modes (flexlink.control.laws.ModalDamping), for robust ADRC
  and LADRC alike. On the paper's ESO without it (the paper's hub-only law, kf = 0) the undamped first mode
  is pumped and a 60 s default move ends with q_r MAE 0.30 rad. With the modes' pull the mode decays even
  at kf = 0, but the loop then loses it to a link 20 % softer or stiffer than the model, or without
  payload; kf = 30 holds every case of that set (flexlink stability). Every 60 s run of the default set
  (Mc = 0, 0.3, 1 kg, a payload change; both laws) ends with q_r SSE <= 1.4e-7 rad and q_f1 SSE <= 2.1e-7
  m, the vibration decaying (docs/parameters.md).
"""

PRESETS: Final[Mapping[str, Mapping[str, float]]] = MappingProxyType({
    "default": DEFAULT,
    "paper": PAPER,
    "paper_experiment": PAPER_EXPERIMENT,
})
"""Presets by the name the CLI's ``--preset`` takes."""
