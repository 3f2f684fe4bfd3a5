"""What an identification says: the table, the JSON, the parameter file the graphs load and the report
(measured against predicted response in time and frequency, PNG)."""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from flexlink.identify.design import Design, design_text
from flexlink.identify.fit import FREE, Identification, linear_system, respond
from flexlink.identify.subspace import Mode, modes_of
from flexlink.model.arm import ARM_PARAMS

UNITS = {"EI": "N m^2", "zeta": "-", "I_M": "kg m^2", "Mc": "kg", "Beq": "N m s/rad",
         "gauge_m_per_volt": "m/V", "f1_clamped": "Hz", "f2_clamped": "Hz", "f1_free": "Hz",
         "b": "1/(kg m^2)"}
DERIVED_TEXT = {"f1_clamped": "first clamped mode", "f2_clamped": "second clamped mode",
                "f1_free": "first mode, hub free", "b": "b = 1/M_r* (eq. 12)"}
#: The controller's b bracket around the identified b: the shipped rig set's ratios (350 and 540 around
#: 435), widened to 3 sigma if the fit is less certain than that
B_BRACKET = (0.80, 1.25)


def _rows(res: Identification) -> list[tuple[str, float, float, float]]:
    rows = [(k, res.start[k], res.params[k], res.sigma[k]) for k in FREE]
    rows += [(k, res.start_derived[k], res.derived[k], res.sigma[k]) for k in res.derived]
    return rows


def summary_lines(res: Identification) -> list[str]:
    step = 2.0 * math.pi / res.start["counts_per_rev"]
    out = []
    for r, hub, gauge in zip(res.records, res.hub, res.gauge, strict=True):
        out.append(f"{r.name}: {r.duration:.1f} s, {int(r.measured.sum())} samples; residuals: hub "
                   f"{1e3 * hub.rms:.3g} mrad rms ({hub.rms / (step / math.sqrt(12)):.2f} x the encoder's "
                   f"quantisation), gauge {1e3 * gauge.rms:.3g} mV rms ({100 * gauge.unexplained:.2g} % of "
                   "its variation)")
    return out


def text(res: Identification) -> str:
    lines = summary_lines(res)
    lines += ["", "| parameter | unit | start | identified | 1 sigma | change |", "|---|---|---|---|---|---|"]
    for name, start, value, sigma in _rows(res):
        change = f"{100 * (value - start) / start:+.1f} %" if start else "-"
        label = DERIVED_TEXT.get(name, name)
        lines.append(f"| {label} | {UNITS[name]} | {start:.5g} | {value:.5g} | {sigma:.2g} | {change} |")
    lines.append(f"\nreduced chi^2 {res.chi2:.3f}; {res.evaluations} model runs. The sigmas are the fit's "
                 "(measurement noise only): model error is not in them.")
    return "\n".join(lines)


def crosscheck_rows(res: Identification, subspace: list[Mode]) -> list[tuple[Mode, Mode | None]]:
    """Each mode of the identified model (linearised, the hub free on its motor) with the subspace fit's
    nearest in frequency."""
    Ad, _, _ = linear_system(res.params, res.records[0].h)
    ours = modes_of(Ad, res.records[0].h)
    return [(m, min(subspace, key=lambda s: abs(s.frequency - m.frequency)) if subspace else None)
            for m in ours]


def crosscheck_text(rows: list[tuple[Mode, Mode | None]]) -> str:
    lines = ["", "cross-check: the rig's modes (hub free on its motor), identified model against an N4SID "
             "fit of voltage -> gauge (flexlink.identify.subspace)",
             "| mode | identified Hz | zeta | N4SID Hz | zeta |", "|---|---|---|---|---|"]
    for i, (m, s) in enumerate(rows, 1):
        other = f"{s.frequency:.4g} | {s.zeta:.3g}" if s is not None else "- | -"
        lines.append(f"| {i} | {m.frequency:.4g} | {m.zeta:.3g} | {other} |")
    return "\n".join(lines)


def as_json(res: Identification) -> dict[str, Any]:
    return {
        "records": [{"bag": r.name, "seconds": r.duration, "samples": int(r.measured.sum()),
                     "hub_residual_rad": hub.rms, "gauge_residual_V": gauge.rms,
                     "gauge_unexplained": gauge.unexplained, "theta_offset_rad": off[0],
                     "gauge_offset_V": off[1]}
                    for r, hub, gauge, off in zip(res.records, res.hub, res.gauge, res.offsets, strict=True)],
        "parameters": {k: {"start": s, "value": v, "sigma": e, "unit": UNITS[k]}
                       for k, s, v, e in _rows(res)},
        "reduced_chi2": res.chi2,
        "fixed": {k: v for k, v in res.start.items() if k in ("L", "rho", "Ic", "rc", "modes", "C1", "C2")},
    }


def b_bracket(res: Identification) -> tuple[float, float]:
    b, sb = res.derived["b"], res.sigma["b"]
    return min(B_BRACKET[0] * b, b - 3 * sb), max(B_BRACKET[1] * b, b + 3 * sb)


def params_file(res: Identification, design: Design) -> dict[str, Any]:
    """The parameters of the identified rig for ``flexlink launch --params-file``: the bridge's physics
    (its observer and the virtual board's model), every control node's ``model.*`` and the designed ESO
    and law parameters (:mod:`flexlink.identify.design`)."""
    p = res.params
    model = {f"model.{s.name}": p[s.name] for s in ARM_PARAMS}
    return {
        "hardware_bridge": {"ros__parameters": {k: p[k] for k in FREE}},
        "eso": {"ros__parameters": {**model, **design.eso}},
        "controller": {"ros__parameters": {**model, **design.controller}},
    }


def _frf(res: Identification, p: dict[str, float], f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The model's frequency responses (V -> theta [rad/V], V -> gauge [V/V]) at ``f`` [Hz]."""
    h = res.records[0].h
    Ad, Bd, c = linear_system(p, h)
    n = len(Ad) // 2
    C = np.zeros((2, len(Ad)))
    C[0, 0] = 1.0
    C[1, 1:n] = c / p["gauge_m_per_volt"]
    out = np.array([C @ np.linalg.solve(np.exp(2j * np.pi * fk * h) * np.eye(len(Ad)) - Ad, Bd) for fk in f])
    return out[:, 0], out[:, 1]


def design_json(d: Design) -> dict[str, Any]:
    return {"eso": d.eso, "controller": d.controller, "certified": d.certified,
            "candidates": [asdict(c) for c in d.candidates],
            "box": {"corners": d.corners, "stable": d.box_stable, "delay_margin_samples": d.box_margin,
                    "slowest_decay_per_s": d.box_decay},
            "graph_gains": asdict(d.shipped)}


def write_report(res: Identification, design: Design, crosscheck: str, directory: Path, provenance: str
                 ) -> Path:
    """DIR/report.md, DIR/identify_time.png and DIR/identify_frequency.png."""
    import scipy.signal

    from flexlink.analysis.report import new_figure, save_figure

    directory.mkdir(parents=True, exist_ok=True)
    r = res.records[0]
    h = r.h
    step = 2.0 * math.pi / res.start["counts_per_rev"]
    theta = res.start["encoder_sign"] * r.counts * step
    pred_theta, dg = respond(res.params, h, r.volts)
    pred_theta = pred_theta + res.offsets[0][0]
    pred_gauge = dg / res.params["gauge_m_per_volt"] + res.offsets[0][1]
    t = np.arange(r.volts.size) * h
    mid = slice(max(0, t.size // 2 - int(2.5 / h)), t.size // 2 + int(2.5 / h))
    fig, axes = new_figure(3, 1, f"{r.name}: measured and predicted (identified model), 5 s mid-record")
    axes[0, 0].plot(t[mid], r.volts[mid], lw=0.8)
    axes[0, 0].set_ylabel("V applied (V)")
    for ax, y, yhat, unit in ((axes[1, 0], theta, pred_theta, "theta (rad)"),
                              (axes[2, 0], r.gauge, pred_gauge, "gauge (V)")):
        ax.plot(t[mid], y[mid], lw=0.9, label="measured")
        ax.plot(t[mid], yhat[mid], "--", lw=0.9, label="predicted")
        ax.set_ylabel(unit)
    axes[1, 0].legend(fontsize=7, loc="upper right")
    save_figure(fig, directory / "identify_time.png")

    m = r.measured
    nper = min(int(10.0 / h), r.volts.size // 4)
    u = r.volts - r.volts.mean()
    f, Puu = scipy.signal.welch(u, fs=1 / h, nperseg=nper)
    band = (f >= 0.3) & (f <= 30.0)
    fig, axes = new_figure(2, 1, "frequency response from the applied voltage (H1 estimate, Welch)")
    for ax, y, label in ((axes[0, 0], np.where(m, theta, 0.0), "theta / V"),
                         (axes[1, 0], np.where(m, r.gauge, 0.0), "gauge / V")):
        _, Puy = scipy.signal.csd(u, y - y.mean(), fs=1 / h, nperseg=nper)
        ax.loglog(f[band], np.abs(Puy[band] / Puu[band]), lw=0.9, label="measured")
        ax.set_ylabel(label)
    for p, style, label in ((res.start, ":", "start model"), (res.params, "--", "identified")):
        hub, gauge = _frf(res, p, f[band])
        axes[0, 0].loglog(f[band], np.abs(hub), style, lw=0.9, label=label)
        axes[1, 0].loglog(f[band], np.abs(gauge), style, lw=0.9, label=label)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    fig.axes[-1].set_xlabel("f (Hz)")
    fig.tight_layout()
    fig.savefig(directory / "identify_frequency.png", dpi=100)
    import matplotlib.pyplot as plt

    plt.close(fig)
    report = directory / "report.md"
    report.write_text("\n".join([
        "# Identification", "", provenance, "", text(res), crosscheck, design_text(design), "",
        "![measured and predicted](identify_time.png)", "",
        "![frequency response](identify_frequency.png)", ""]))
    return report
