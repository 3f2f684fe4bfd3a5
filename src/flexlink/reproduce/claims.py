"""A verdict per claim of the paper's Sections 4-5, computed from the rows, and the paper's contradictions,
computed from its printed numbers."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from flexlink.reproduce.paper import (
    _DEFAULTS,
    KS_BEYOND,
    KS_FIG4,
    KS_PAPER,
    LAW_TITLE,
    OMEGA0_BEYOND,
    OMEGA0_PAPER,
    PAPER,
    PRESETS,
    TABLE_SCALE,
)
from flexlink.reproduce.runs import GraphRun, Run


@dataclass(frozen=True)
class Verdict:
    claim: str
    source: str
    verdict: str  # "holds", "does not hold", "contradiction", "not run"
    evidence: str


def _holds(ok: bool) -> str:
    return "holds" if ok else "does not hold"


def _rmse(result: Mapping[str, Any], coord: str = "q_r") -> float:
    return float(result["metrics"][coord]["RMSE"])


def _g(x: float, unit: str = "") -> str:
    """``x`` to 3 digits with its unit, or "diverged" (a diverged run's errors are infinite), unitless."""
    return "diverged" if x == math.inf else f"{x:.3g}{' ' + unit if unit else ''}"


def sweep(results: Mapping[Run, dict[str, Any]], table: str, preset: str, name: str) -> dict[float, dict]:
    """{value of ``name``: result} of one sweep."""
    return {
        r.values[name]: res
        for r, res in results.items()
        if r.table == table and r.preset == preset and name in r.values
    }


def _omega0_claims(results: Mapping[Run, dict[str, Any]], tag: str, preset: str) -> list[Verdict]:
    """Table II-III, Fig. 3: the omega0 sweep (a whole sweep, or no verdict on it)."""
    out: list[Verdict] = []
    w = sweep(results, "II", preset, "omega0")
    if set(OMEGA0_PAPER + OMEGA0_BEYOND) <= set(w):  # a whole sweep, or no verdict on it
        rm = {k: _rmse(v) for k, v in w.items()}
        ch = {k: v["chatter_Nm"] for k, v in w.items()}
        est = {k: v["estimation"]["x1"] for k, v in w.items()}
        band = [rm[k] for k in OMEGA0_PAPER[1:-1]]  # 150 ... 250
        falls = rm[250.0] < rm[150.0] and all(b <= a * 1.02 for a, b in zip(band, band[1:], strict=False))
        out.append(
            Verdict(
                tag + "RMSE falls as omega0 rises from 150 to 250 rad/s",
                "Sec. 4, Table II, Fig. 3",
                _holds(falls),
                f"q_r RMSE {_g(rm[150.0], 'rad')} at 150, {_g(rm[200.0])} at 200, {_g(rm[250.0])} at 250",
            )
        )
        out.append(
            Verdict(
                tag + "omega0 < 100: smooth but with high error",
                "Sec. 4, Table II",
                _holds(rm[20.0] > 2 * rm[250.0]),
                f"q_r RMSE {_g(rm[20.0], 'rad')} at 20 vs {_g(rm[250.0])} at 250",
            )
        )
        top = max(OMEGA0_BEYOND, key=lambda k: rm[k])
        rises = rm[top] > rm[250.0] and ch[400.0] > ch[250.0]
        out.append(
            Verdict(
                tag + "above omega0 ~ 260 the error increases and chattering appears",
                "Sec. 4, Tables II-III",
                _holds(rises),
                f"q_r RMSE {_g(rm[250.0], 'rad')} at 250, {_g(rm[top])} at {top:g} (largest beyond "
                f"250); torque chatter {_g(ch[250.0])} -> {_g(ch[400.0], 'N m/sample')} at 400",
            )
        )
        best = min(rm, key=rm.get)
        out.append(
            Verdict(
                tag + "the best omega0 is 250 rad/s",
                "Sec. 4",
                _holds(240.0 <= best <= 260.0),
                f"smallest q_r RMSE at omega0 = {best:g} ({_g(rm[best], 'rad')})",
            )
        )
        out.append(
            Verdict(
                tag + "the estimate converges faster (smaller error) as omega0 rises",
                "Sec. 4, Table III",
                _holds(est[250.0] < est[150.0] and est[400.0] < est[250.0]),
                f"x1 estimation RMSE {_g(est[150.0], 'rad')} at 150, {_g(est[250.0])} at 250, "
                f"{_g(est[400.0])} at 400",
            )
        )
    return out


def _ks_claims(results: Mapping[Run, dict[str, Any]], tag: str, preset: str) -> list[Verdict]:
    """Table IV, Fig. 4: the Ks sweep."""
    out: list[Verdict] = []
    k = sweep(results, "IV", preset, "Ks")
    if set(KS_PAPER + KS_BEYOND + KS_FIG4) <= set(k):
        rm = {x: _rmse(v) for x, v in k.items()}
        ch = {x: v["chatter_Nm"] for x, v in k.items()}
        out.append(
            Verdict(
                tag + "errors are reduced as Ks rises up to 0.018",
                "Sec. 4, Table IV, Fig. 4",
                _holds(rm[0.018] <= rm[0.010] and rm[0.018] <= rm[0.002]),
                f"q_r RMSE {_g(rm[0.002], 'rad')} at Ks 0.002, {_g(rm[0.010])} at 0.010, "
                f"{_g(rm[0.018])} at 0.018",
            )
        )
        worse = rm[0.198] > rm[0.018] and ch[0.198] > ch[0.018]
        out.append(
            Verdict(
                tag + "beyond Ks = 0.018 chattering appears and the performance worsens",
                "Sec. 4, Table IV, Fig. 4",
                _holds(worse),
                f"q_r RMSE {_g(rm[0.018])} -> {_g(rm[0.198], 'rad')} (0.198), {_g(rm[2.0])} (2); "
                f"chatter {_g(ch[0.018])} -> {_g(ch[0.198])} -> {_g(ch[2.0], 'N m/sample')}",
            )
        )
    return out


def _table_v_claims(results: Mapping[Run, dict[str, Any]], tag: str, preset: str) -> list[Verdict]:
    """Table V against traditional ADRC, and what rests on its rows: Table VI and Fig. 8."""
    out: list[Verdict] = []
    v = {
        r.law: res for r, res in results.items() if r.table == "V" and r.preset == preset and not r.params
    }
    if "robust_adrc" in v and "ladrc" in v:
        rob, lad = v["robust_adrc"]["metrics"]["q_r"], v["ladrc"]["metrics"]["q_r"]
        better = [
            m
            for m in ("MAE", "RMSE", "OS", "ST")
            if rob[m] is not None and (lad[m] is None or rob[m] < lad[m])
        ]
        out.append(
            Verdict(
                tag + "robust ADRC beats traditional ADRC in MAE, RMSE, OS and ST",
                "Sec. 4, Table V, Figs. 5-6",
                _holds(len(better) == 4),
                "robust better in " + (", ".join(better) or "none") + "; " + _pair(rob, lad),
            )
        )
        out.append(
            Verdict(
                tag + "traditional ADRC has the lower SSE (the switching term chatters)",
                "Sec. 4, Table V",
                _holds(lad["SSE"] < rob["SSE"]),
                f"SSE robust {_g(rob['SSE'])}, traditional {_g(lad['SSE'], 'rad')}",
            )
        )
        vi = [res for r, res in results.items() if r.table == "VI" and r.preset == preset]
        if vi:
            u, base = vi[0], v["robust_adrc"]
            ru, rb = _rmse(u), _rmse(base)
            out.append(
                Verdict(
                    tag + "with f != f_hat, b != b_hat the performance is not affected much",
                    "Sec. 4, Table VI, Fig. 7",
                    _holds(ru <= 2 * rb),
                    f"q_r RMSE {_g(rb)} -> {_g(ru, 'rad')}",
                )
            )
            out.append(
                Verdict(
                    tag + "... and chattering is reduced, the errors smaller",
                    "Sec. 4, Table VI",
                    _holds(ru < rb and u["chatter_Nm"] < base["chatter_Nm"]),
                    f"q_r RMSE {_g(rb)} -> {_g(ru, 'rad')}; chatter {_g(base['chatter_Nm'])} -> "
                    f"{_g(u['chatter_Nm'], 'N m/sample')}",
                )
            )
        ct = [res for r, res in results.items() if r.table == "fig8"]
        if ct:
            rc, rr = _rmse(ct[0]), _rmse(v["robust_adrc"])
            out.append(
                Verdict(
                    tag + "computed torque tracks well, with larger errors than robust ADRC",
                    "Sec. 4, Fig. 8",
                    _holds(rc < 0.01 * _MOVE and rc > rr),
                    f"q_r RMSE computed torque {_g(rc)}, robust ADRC {_g(rr, 'rad')} "
                    f"(move {_MOVE:.3g} rad)",
                )
            )
    return out


def _rig_claims(graph: Sequence[GraphRun]) -> list[Verdict]:
    """Sec. 5, Fig. 12: the paper's experiment set on the virtual rig."""
    out: list[Verdict] = []
    for g in graph:
        if g.name.startswith("virtual rig, paper"):
            if g.metrics is None:
                out.append(
                    Verdict(
                        "[rig] robust ADRC tracks the desired trajectories on the rig",
                        "Sec. 5, Fig. 12",
                        "not run",
                        g.error,
                    )
                )
            else:
                r = g.metrics["q_r"]
                out.append(
                    Verdict(
                        "[rig, paper experiment set] robust ADRC tracks the desired trajectories",
                        "Sec. 5, Fig. 12",
                        _holds(r["RMSE"] < 0.05 * _MOVE),
                        f"virtual rig q_r RMSE {_g(r['RMSE'], 'rad')}, MAE {_g(r['MAE'], 'rad')} (move "
                        f"{_MOVE:.3g} rad); not hardware tested",
                    )
                )
    return out


def verdicts(results: Mapping[Run, dict[str, Any]], graph: Sequence[GraphRun] = ()) -> list[Verdict]:
    """A verdict per numbered claim of Sections 4-5 that the runs cover, for ours with the paper's set
    (the claims are about it); the default set's figures are in the evidence."""
    out: list[Verdict] = []
    for preset in PRESETS:
        tag = f"[{preset} set] "
        for claims in (_omega0_claims, _ks_claims, _table_v_claims):
            out += claims(results, tag, preset)
    return out + _rig_claims(graph)


_MOVE = abs(_DEFAULTS["q1"] - _DEFAULTS["q0"])  # the default move [rad] (flexlink.trajectory)


def _pair(rob: Mapping[str, Any], lad: Mapping[str, Any]) -> str:
    return ", ".join(
        f"{m} {_g(rob[m]) if rob[m] is not None else '-'} vs {_g(lad[m]) if lad[m] is not None else '-'}"
        for m in ("MAE", "RMSE", "OS", "ST")
    )


def paper_contradictions(duration: float = 10.0, window: float = 1.0) -> list[Verdict]:
    """Where the paper's printed numbers contradict each other (computed from :data:`PAPER`).

    The RMSE bound: over a run of ``duration`` s whose last ``window`` s have mean |e| = SSE,
    RMSE^2 >= (window/duration) mean(e^2 over the window) >= (window/duration) SSE^2 (Jensen), so
    RMSE >= SSE sqrt(window/duration). The paper does not state its run length; Figs. 5-7 span 10 s."""
    out = []
    t2, t4 = PAPER["II"]["q_r"][250.0] / TABLE_SCALE["II"], PAPER["IV"]["q_r"][0.018] / TABLE_SCALE["IV"]
    out.append(
        Verdict(
            "Table II and Table IV report the same run (omega0 = 250, Ks = 0.018) alike",
            "Tables II, IV",
            "contradiction",
            f"q_r RMSE {t2:.4g} rad in Table II, {t4:.4g} rad in Table IV: {t2 / t4:.0f} times apart",
        )
    )
    row = PAPER["II"]["q_r"]
    numbers = [v for v in row.values() if v is not None]
    labels = [w for w in OMEGA0_PAPER if w != 260.0]  # as printed: 0-20, 150, ..., 250
    literal = dict(zip(labels, numbers, strict=True))
    best = min(literal, key=literal.get)
    out.append(
        Verdict(
            "Tables II and III have one cell per printed column",
            "Tables II, III",
            "contradiction",
            f"13 cells ('No Tracking' and 12 numbers) under 12 labels (0-20, 150 ... 250). Read as printed, "
            f"Table II's smallest q_r RMSE is at omega0 = {best:g} and omega0 = 250 has {literal[250.0]:g} "
            "x10^-3 rad, against the text's 'best value 250'; read with the numbers shifted to 150 ... 260 "
            "(what flexlink assumes), 250 is the best and 260 the first with chattering, as the text says",
        )
    )
    for table, law in (("V", "robust_adrc"), ("V", "ladrc"), ("VI", "robust_adrc")):
        for coord, m in PAPER[table][law].items():
            bound = m["SSE"] * math.sqrt(window / duration)
            if m["RMSE"] < bound:
                longest = (m["SSE"] / m["RMSE"]) ** 2 * window
                out.append(
                    Verdict(
                        f"Table {table} {LAW_TITLE[law]} {coord}: RMSE and SSE are consistent",
                        f"Table {table}",
                        "contradiction",
                        f"RMSE {m['RMSE']:g} < SSE sqrt({window:g} s/{duration:g} s) = {bound:.2g}: "
                        f"impossible for any run shorter than {longest:.0f} s",
                    )
                )
    return out


