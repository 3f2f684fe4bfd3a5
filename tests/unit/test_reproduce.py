"""flexlink reproduce: its rows are `flexlink simulate` with the listed parameters, its verdicts follow the
numbers, the paper's own contradictions are derived, diverged runs are results, the output formats."""

from __future__ import annotations

import json
import math
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import flexlink
from flexlink import reproduce as rp
from flexlink.reproduce.claims import _g
from flexlink.reproduce.tables import _cell
from flexlink.sim import run as simulate_run

FLEXLINK = [sys.executable, "-m", "flexlink"]


@pytest.fixture(scope="module")
def table5() -> rp.Reproduction:
    return rp.reproduce(["table5", "table6"], jobs=2, graph=False)


def test_every_row_is_flexlink_simulate_with_the_parameters_it_lists(table5):
    runs = list(table5.runs)
    assert {(r.table, r.law, r.preset) for r in runs} >= {
        ("V", "robust_adrc", "paper"), ("V", "ladrc", "default"), ("VI", "robust_adrc", "default")}
    for r in runs[:2] + [next(r for r in runs if r.table == "VI")]:  # the command line itself, for three
        words = shlex.split(r.command())[1:]  # "flexlink simulate ..." -> the CLI's arguments
        done = subprocess.run([*FLEXLINK, *words, "--json"], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout)["metrics"] == table5.runs[r]["metrics"], r.command()


def test_the_pool_gives_what_one_process_gives(table5):
    r = next(iter(table5.runs))
    assert rp.execute(r)["metrics"] == table5.runs[r]["metrics"]


def test_table_v_rows_carry_the_paper_values_as_printed_and_ours_per_set(table5):
    title, header, rows = rp.metric_table(table5.runs, "V")
    assert header[2:7] == ["MAE", "RMSE", "OS (%)", "ST (s)", "SSE"]
    labels = [row[1] for row in rows]
    assert labels.count("paper, robust ADRC") == 3  # one per coordinate
    assert "ours, robust ADRC, default set, kf=0" in labels  # the modal damping as its own row
    # beyond the paper: both ESO laws of both sets on the SRV02's encoder, the paper's ESO the louder
    q_r = rows[:next(i for i, row in enumerate(rows) if row[0] == "q_f1")]  # the coordinate names its block
    chatter = {row[1]: float(row[7]) for row in q_r if "encoder_counts=4096" in row[1]}
    assert set(chatter) == {f"ours, {rp.LAW_TITLE[law]}, {preset} set, encoder_counts=4096"
                            for law in ("robust_adrc", "ladrc") for preset in ("paper", "default")}
    assert chatter["ours, robust ADRC, default set, encoder_counts=4096"] < \
        chatter["ours, robust ADRC, paper set, encoder_counts=4096"] / 10
    printed = next(row for row in rows if row[0] == "q_r" and row[1] == "paper, robust ADRC")
    assert printed[2:7] == ["0.009", "4e-05", "0", "6.02", "0.0002"]  # Table V, q_r, robust ADRC


def _fake(rmse_robust: float, rmse_ladrc: float, sse_robust: float, sse_ladrc: float) -> dict:
    def res(rmse: float, sse: float) -> dict:
        q_r = {"MAE": 10 * rmse, "RMSE": rmse, "OS": rmse, "ST": 4 + rmse, "SSE": sse}
        return {"metrics": {"q_r": q_r}, "chatter_Nm": 0.0, "estimation": {"x1": 0.0}}

    return {rp.Run("V", "robust_adrc", "paper"): res(rmse_robust, sse_robust),
            rp.Run("V", "ladrc", "paper"): res(rmse_ladrc, sse_ladrc)}


def test_the_table_v_verdicts_follow_the_numbers():
    def verdict(results: dict, claim: str) -> str:
        return next(v.verdict for v in rp.verdicts(results) if claim in v.claim)

    beats, sse = "beats traditional ADRC", "has the lower SSE"
    assert verdict(_fake(1e-4, 1e-3, 2e-4, 1e-5), beats) == "holds"
    assert verdict(_fake(1e-4, 1e-3, 2e-4, 1e-5), sse) == "holds"
    assert verdict(_fake(1e-3, 1e-4, 1e-5, 2e-4), beats) == "does not hold"
    assert verdict(_fake(1e-3, 1e-4, 1e-5, 2e-4), sse) == "does not hold"


def test_the_paper_contradicts_itself_where_rmse_and_sse_cannot_both_be_true():
    """mean |e| over the last 1 s = SSE gives RMSE >= SSE sqrt(1 s / T) (Jensen): Table V's robust q_r
    (RMSE 4e-5, SSE 2e-4) needs T >= (2e-4 / 4e-5)^2 s = 25 s; Table V's traditional q_r (5e-1, 3e-5) does
    not contradict."""
    found = {v.claim: v for v in rp.paper_contradictions(duration=10.0)}
    v = found["Table V robust ADRC q_r: RMSE and SSE are consistent"]
    assert v.verdict == "contradiction" and "shorter than 25 s" in v.evidence
    assert not any("traditional ADRC q_r" in claim for claim in found)
    same = found["Table II and Table IV report the same run (omega0 = 250, Ks = 0.018) alike"]
    assert f"{0.1828 / 35.25e-6:.0f} times" in same.evidence


def test_a_diverged_run_is_a_result_shown_as_diverged_and_null_in_json():
    run = rp.Run("II", "robust_adrc", "paper", (("omega0", 20.0),))
    with pytest.raises(Exception, match="non-finite"):
        simulate_run("robust_adrc", "paper", omega0=20.0)  # what the run does on its own
    res = rp.execute(run)
    assert "non-finite" in res["diverged"] and res["metrics"]["q_r"]["RMSE"] == math.inf
    rep = rp.Reproduction(("table2",), {run: res}, [], 0.0)
    line = next(json.loads(x) for x in rep.json_lines() if '"source": "ours"' in x)
    assert line["metrics"]["q_r"]["RMSE"] is None and line["diverged"]
    assert _cell(res["metrics"]["q_r"]["RMSE"]) == "diverged"
    # in a verdict's numbers a diverged value carries no unit ("q_r RMSE diverged rad at 20" read wrong)
    assert (_g(math.inf, "rad"), _g(0.00123, "rad"), _g(2.0)) == ("diverged", "0.00123 rad", "2")


def test_json_is_one_strict_object_per_line_with_the_papers_values_as_paper_rows(tmp_path):
    done = subprocess.run([*FLEXLINK, "reproduce", "table5", "--json", "--no-graph", "--jobs", "2",
                           "--report", str(tmp_path / "rep")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    objects = [json.loads(line, parse_constant=lambda c: pytest.fail(f"{c} in JSON")) for line in
               done.stdout.splitlines()]
    runs = [o for o in objects if "table" in o]
    assert {"table", "source", "preset", "params", "metrics"} <= set(runs[0])
    paper = [o for o in runs if o["source"] == "paper"]
    assert paper and all(o["preset"] is None for o in paper)
    assert {o["preset"] for o in runs if o["source"] == "ours"} == {"paper", "default"}
    assert any("verdict" in o for o in objects)
    report = (tmp_path / "rep" / "report.md").read_text()
    # where it comes from: the command, the date, the commit and the machine's speed
    assert "Generated by `flexlink reproduce table5 --report DIR`. Run " in report
    assert " UTC on commit " in report and "calibration (1e7 pure-Python additions) " in report
    figures = [line.split("(")[-1].rstrip(")") for line in report.splitlines() if line.startswith("![")]
    assert figures and all((tmp_path / "rep" / f).is_file() for f in figures)
    assert "## Verdicts" in report and "Table V" in report


@pytest.mark.parametrize("args, message", [
    (["table9"], "unknown 'table9'; known: table2, table3, table4, table5, table6, fig8, fig12 ("),  # no []
    (["--jobs", "0"], "must be >= 1"),
])
def test_bad_arguments_exit_2_with_the_reason(args, message):
    done = subprocess.run([*FLEXLINK, "reproduce", *args], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and message in done.stderr and "Traceback" not in done.stderr


def test_python_dash_m_flexlink_is_the_command():
    done = subprocess.run([*FLEXLINK, "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "reproduce" in done.stdout
    assert Path(flexlink.__file__).with_name("__main__.py").is_file()


def test_a_text_table_keeps_its_lines_within_the_width_and_a_table_gets_its_own_contradictions_only():
    long = "evidence " * 40
    table = rp.text_table("Verdicts", ["verdict", "evidence"], [["holds", long], ["does not hold", "short"]])
    lines = table.splitlines()
    assert max(map(len, lines)) <= rp.TEXT_WIDTH and len(lines) > 4  # wrapped, not cut
    assert " ".join(" ".join(lines[2:-1]).split()) == " ".join(("holds " + long).split())
    table5 = rp.Reproduction(("table5",), {}, [], 0.0)
    sources = {v.source for v in table5.verdicts() if v.verdict == "contradiction"}
    assert sources == {"Table V"} and len(rp.paper_contradictions()) > 2  # not the other tables' (II-IV, VI)


def test_a_rig_runs_row_shows_what_it_asks_of_the_motor():
    from flexlink.reproduce.runs import GraphRun, torque_figures
    from flexlink.reproduce.tables import graph_table

    tau = np.array([0.0, 0.1, 0.1, 0.0, math.nan])  # a NaN (a sample without a command) is left out
    got = torque_figures(tau, 1e-3)
    # changes 0.1, 0, -0.1: RMS sqrt(0.02 / 3); the chatter window (2 s) spans the whole run: mean 0.2 / 3
    assert got == pytest.approx({"step_rms": math.sqrt(0.02 / 3), "chatter": 0.2 / 3, "max_abs": 0.1})
    metric = {"MAE": 1e-3, "RMSE": 5e-4, "SSE": 1e-5}
    g = GraphRun("virtual rig, default virtual rig set", "flexlink launch virtual_robust_adrc", {},
                 metrics={"q_r": metric, "q_f1": metric}, extra={"torque": got})
    lockstep = GraphRun("lockstep graph, robust ADRC, default set", "flexlink launch sim_robust_adrc", {},
                        metrics={"q_r": metric, "q_f1": metric})
    _, header, rows = graph_table([lockstep, g], None)
    step = header.index("torque change per sample, RMS (N m)")
    assert rows[1][step] == _cell(math.sqrt(0.02 / 3)) and rows[0][step] == "-"  # no bag, no figure
