"""From an identified rig to gains: the modal damping the identified model allows, certified over the
identification's uncertainty.

The structure is the default set's (docs/parameters.md): robust ADRC whose ESO computes the first mode's
pull on the hub from the measured modal state (``observer_modes: 1``, along the identified model) and
whose law damps the modes along it (``kf``). The graph's own gains (its ESO bandwidth, lambda, Ks, phi,
torque limit) are kept; what the identified arm sets is b_hat (b0, and [b_min, b_max] around b), the model
every node believes, and (pull_gain, kf): the pair on PULL_GRID x KF_GRID whose loop's slowest pole decays
fastest, among those the certificate (:mod:`flexlink.control.stability`) finds stable with at least
MIN_MARGIN samples of delay margin at the rig's computation delay (a command computed from sample k is
applied from sample k + 1: DELAY). The chosen set is then certified at every corner of the box of the free
parameters at +-2 sigma.

Why pull_gain is searched and not 1 (the identified model's own pull): a pull above the model's damps the
first mode faster on these arms. On the issue 20 example rig, identified, kf 30 decays at 1.03 1/s with
pull_gain 1 and 1.20 with 1.2, and the graph's own set believing the data sheet (a link a third stiffer
than that rig) decays at 1.74 (tests/unit/test_identify.py).

What the certificate's loop leaves out on a rig: the bridge's modal observer (the ESO takes the modal
state as measured), the motor's uncompensated friction Beq (the bridge compensates the back-EMF C2 only;
Beq damps the hub: it can only help) and the encoder's quantisation beyond its noise figure.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from flexlink.control.presets import DEFAULT
from flexlink.identify.fit import FREE, Identification
from flexlink.model.arm import ARM_PARAMS

KF_GRID = (0.0, 5.0, 10.0, 20.0, 30.0, 40.0, 60.0)
PULL_GRID = (1.0, 1.2, 1.5)
DELAY = 1
MIN_MARGIN = 3
BOX_SIGMA = 2.0
#: The ESO's and the robust ADRC law's parameters a graph's eso and controller carry, by node
ESO_NAMES = ("omega0", "b0", "h", "observer_modes", "pull_gain")
LAW_NAMES = ("Ks", "lambda", "epsilon", "b_min", "b_max", "phi", "kf", "torque_limit")


@dataclass(frozen=True)
class Candidate:
    """One (pull_gain, kf) tried at the identified arm: stable?, its delay margin [samples], the slowest
    decay [1/s]."""

    pull_gain: float
    kf: float
    stable: bool
    margin: int
    decay: float


@dataclass(frozen=True)
class Design:
    """The designed set (``eso``, ``controller``: node parameters), the candidates tried, the box check
    (corners tried, the worst margin and decay over them) and the shipped gains' own certificate."""

    eso: dict[str, Any]
    controller: dict[str, Any]
    candidates: tuple[Candidate, ...]
    corners: int
    box_stable: bool
    box_margin: int
    box_decay: float
    shipped: Candidate

    @property
    def certified(self) -> bool:
        return self.box_stable and self.box_margin >= MIN_MARGIN


def certify_gains(arm: Mapping[str, float], believed: Mapping[str, float], eso: Mapping[str, Any],
                  law: Mapping[str, Any], counts: int) -> Candidate:
    """The certificate at DELAY of robust ADRC with the node parameters ``eso`` and ``law`` (ESO_NAMES,
    LAW_NAMES) on the arm ``arm`` whose ESO and law believe ``believed`` (arm parameters by name), on a
    ``counts``-count encoder. What the two leave out is the ``default`` preset's, so ``law`` must give kf
    and ``eso`` observer_modes and pull_gain."""
    from flexlink.control.stability import certify
    from flexlink.sim import RunConfig

    config = RunConfig.from_values(
        "robust_adrc", "default", **{s.name: arm[s.name] for s in ARM_PARAMS},
        **{f"model.{s.name}": believed[s.name] for s in ARM_PARAMS}, **eso, **law, encoder_counts=counts)
    c = certify(config, DELAY)
    margin = c.delay_margin if c.stable and c.delay_margin is not None else -1
    return Candidate(float(eso["pull_gain"]), float(law["kf"]), c.stable, margin,
                     -math.log(c.spectral_radius) / float(eso["h"]) if c.spectral_radius > 0 else math.inf)


def design(res: Identification, eso: Mapping[str, Any], controller: Mapping[str, Any],
           b_range: tuple[float, float]) -> Design:
    """The set for the identified rig (see the module docstring); ``eso`` and ``controller`` are the
    graph's node parameters (only ESO_NAMES and LAW_NAMES are read), ``b_range`` [b_min, b_max]."""
    p = res.params
    counts = int(res.start["counts_per_rev"])
    shipped_eso = {k: eso[k] for k in ESO_NAMES if k in eso}
    shipped_law = {k: controller[k] for k in LAW_NAMES if k in controller}
    shipped_law.setdefault("kf", 0.0)
    for name in ("observer_modes", "pull_gain"):  # the node's defaults: the default preset's
        shipped_eso.setdefault(name, DEFAULT[name])
    believed = {s.name: controller.get(f"model.{s.name}", p[s.name]) for s in ARM_PARAMS}
    shipped = certify_gains(p, believed, shipped_eso, shipped_law, counts)
    b_min, b_max = b_range
    new_eso = {**shipped_eso, "observer_modes": 1, "b0": math.sqrt(b_min * b_max)}
    law = {**shipped_law, "b_min": b_min, "b_max": b_max}
    candidates = tuple(certify_gains(p, p, {**new_eso, "pull_gain": pull}, {**law, "kf": kf}, counts)
                       for pull in PULL_GRID for kf in KF_GRID)
    fit = [c for c in candidates if c.stable and c.margin >= MIN_MARGIN]
    best = max(fit, key=lambda c: c.decay) if fit else candidates[0]
    new_eso["pull_gain"], law["kf"] = best.pull_gain, best.kf
    worst_margin, worst_decay, stable, corners = math.inf, math.inf, True, 0
    for signs in itertools.product((-1.0, 1.0), repeat=len(FREE)):
        corner = dict(p)
        for k, s in zip(FREE, signs, strict=True):
            corner[k] = max(p[k] + s * BOX_SIGMA * res.sigma[k], 0.0)
        c = certify_gains(corner, p, new_eso, law, counts)
        corners += 1
        stable = stable and c.stable
        worst_margin, worst_decay = min(worst_margin, c.margin), min(worst_decay, c.decay)
    return Design(new_eso, law, candidates, corners, stable, int(worst_margin), float(worst_decay), shipped)


def design_text(d: Design) -> str:
    lines = ["", f"gains for the identified rig (robust ADRC, observer_modes 1; delay {DELAY} sample, "
             f"margin >= {MIN_MARGIN} needed): delay margin (samples) / slowest decay (1/s), or unstable",
             "| kf (1/s) | " + " | ".join(f"pull_gain {g:g}" for g in PULL_GRID) + " |",
             "|---|" + "---|" * len(PULL_GRID)]
    chosen = (d.eso["pull_gain"], d.controller["kf"])
    for kf in KF_GRID:
        cells = []
        for c in (c for c in d.candidates if c.kf == kf):
            cell = f"{c.margin} / {c.decay:.3g}" if c.stable else "unstable"
            cells.append(f"**{cell}** (chosen)" if (c.pull_gain, c.kf) == chosen else cell)
        lines.append(f"| {kf:g} | " + " | ".join(cells) + " |")
    verdict = "certified" if d.certified else "NOT certified"
    lines.append(f"over the +-{BOX_SIGMA:g} sigma box ({d.corners} corners): "
                 f"{'stable' if d.box_stable else 'UNSTABLE'}, delay margin >= {d.box_margin} samples, "
                 f"slowest decay {d.box_decay:.3g} 1/s: {verdict}")
    s = d.shipped
    lines.append(f"the graph's own gains on the identified rig: {'stable' if s.stable else 'UNSTABLE'}, "
                 f"delay margin {s.margin} samples, slowest decay {s.decay:.3g} 1/s")
    return "\n".join(lines)
