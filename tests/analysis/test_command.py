"""`flexlink analyze`: Table V as `flexlink simulate`, JSON, re-estimation, report, and refusals (exit 2)."""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from analysis_bags import REFERENCE_BAG, Event, analyze_cli, analyze_json, assert_same_metrics, write_run
from mcap.reader import make_reader

from flexlink.analysis import load_run
from flexlink.analysis import raw as raw_module
from flexlink.analysis import report as report_module
from flexlink.analysis.evaluate import observer_b0, reestimate
from flexlink.bag import open_reader
from flexlink.control import ESO
from flexlink.metrics import estimation_rmse
from flexlink.sim import run

PNG = b"\x89PNG\r\n\x1a\n"


# --- Table V and JSON ----------------------------------------------------------------------------------
def test_table_v_equals_simulate_for_the_same_run(capsys, bag10, sim10):
    (entry,) = analyze_json(capsys, bag10)["runs"]
    assert_same_metrics(entry["metrics"], sim10.metrics())


def test_json_has_the_documented_shape(capsys, bag10, sim10):
    out = analyze_json(capsys, bag10)
    assert list(out) == ["runs"]
    (entry,) = out["runs"]
    assert list(entry) == ["bag", "law", "metrics", "samples"]
    assert entry["bag"] == str(bag10) and entry["law"] == "robust_adrc"
    assert list(entry["metrics"]) == ["q_r", "q_f1", "q_f2"]
    for coord, row in entry["metrics"].items():
        assert list(row) == ["MAE", "RMSE", "OS", "ST", "SSE"]
        assert (row["OS"] is None) == (coord != "q_r") and (row["ST"] is None) == (coord != "q_r")
    topics = ("joint_states", "reference", "eso/estimate", "controller/status")
    assert entry["samples"] == dict.fromkeys(topics, sim10.t.size)


def test_several_bags_are_analysed_side_by_side(capsys, tmp_path, bag10, sim2):
    other = write_run(tmp_path / "ladrc_run", sim2)
    out = analyze_json(capsys, bag10, other)
    assert [r["bag"] for r in out["runs"]] == [str(bag10), str(other)]
    assert [r["law"] for r in out["runs"]] == ["robust_adrc", "ladrc"]
    assert_same_metrics(out["runs"][1]["metrics"], sim2.metrics())
    code, text, _ = analyze_cli(capsys, bag10, other)
    assert code == 0
    q_r = text.split("\nq_r")[1].split("\n\n")[0].splitlines()
    assert [line.split()[0] for line in q_r[1:]] == ["run10", "ladrc_run"]  # one row per run


def test_text_output_lists_parameter_changes_and_notes(capsys, tmp_path, sim2):
    bag = write_run(tmp_path / "bare", sim2, omit=("eso/estimate",))
    code, out, _ = analyze_cli(capsys, bag)
    assert code == 0
    assert "note: eso/estimate is not in the bag: no f_hat figure" in out
    code, out, _ = analyze_cli(capsys, REFERENCE_BAG)
    assert code == 0 and "/controller set Ks = " in out and "/eso set omega0 = " in out


def test_long_reads_report_progress_every_10_percent_on_a_terminal_only(capsys, bag10, monkeypatch):
    monkeypatch.setattr(raw_module, "PROGRESS_MIN_MESSAGES", 0)
    _, _, err = analyze_cli(capsys, bag10, "--json")
    assert "reading" not in err  # not a terminal: quiet, as before
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    _, _, err = analyze_cli(capsys, bag10, "--json")
    shown = [part for part in err.split("\r\033[K") if "reading" in part]  # redrawn in place
    assert [part.rsplit(" ", 2)[-2] for part in shown] == [str(p) for p in range(10, 101, 10)]


# --- re-estimation (Table III question) ---------------------------------------------------------------
def ramp_error(omega0: float, h: float) -> np.ndarray:
    """Steady estimation error per unit df/dt of the discrete ESO for a disturbance ramp f = c t.

    True extended state over one period with x3 = c t and u = 0: x_k+1 = Phi x_k + d, d = c [h^3/6, h^2/2, h]
    (the ZOH model Phi holds x3 constant; d is the ramp's extra). The current observer's error
    eps = z - x obeys eps_k+1 = A eps_k - (I - Lc C) d with A = (I - Lc C) Phi, so in steady state
    eps = -(I - A)^-1 (I - Lc C) d. (Continuous limit: eps1 = -c/omega0^3, eps2 = -3c/omega0^2.)
    """
    phi, _, lc = ESO(omega0, 47.0, h).discrete_model()
    ilc = np.eye(3) - np.outer(lc, [1.0, 0.0, 0.0])
    d = np.array([h**3 / 6, h**2 / 2, h])
    return -np.linalg.solve(np.eye(3) - ilc @ phi, ilc @ d)


def test_offline_re_estimation_scales_like_the_observer_error_to_a_slow_disturbance(capsys, bag10):
    est = analyze_json(capsys, bag10, "--eso", "omega0=150,200,250")["runs"][0]["estimation"]
    rows = {o["omega0"]: o for o in est["offline"]}
    assert list(rows) == [150.0, 200.0, 250.0] and est["h"] == 1e-3
    # noise-free data: the error is driven by df/dt; |eps| of the discrete observer predicts the ratios
    for w in (150.0, 200.0):
        for i, x in enumerate(("x1", "x2")):
            predicted = ramp_error(w, 1e-3)[i] / ramp_error(250.0, 1e-3)[i]
            assert rows[w][x] / rows[250.0][x] == pytest.approx(predicted, rel=0.02), (w, x)
    assert rows[150.0]["x1"] > rows[200.0]["x1"] > rows[250.0]["x1"]


def test_ramp_error_has_the_continuous_limit():
    eps = ramp_error(20.0, 1e-4)
    assert eps[0] * 20.0**3 == pytest.approx(-1.0, rel=1e-2)
    assert eps[1] * 20.0**2 == pytest.approx(-3.0, rel=1e-2)


def test_offline_re_estimation_equals_the_core_eso_run_directly(capsys, bag10, sim10):
    est = analyze_json(capsys, bag10, "--eso", "omega0=180")["runs"][0]["estimation"]
    b0 = sim10.config.eso["b0"]
    eso = ESO(180.0, b0, 1e-3, x1=sim10.q[0, 0])
    x = np.array([eso.update(sim10.q[k, 0], sim10.tau[k - 1] if k else 0.0) for k in range(sim10.t.size)])
    assert est["b0"] == [b0]
    assert est["offline"][0]["x1"] == estimation_rmse(x[:, 0], sim10.q[:, 0])
    assert est["offline"][0]["x2"] == estimation_rmse(x[:, 1], sim10.dq[:, 0])


def test_offline_at_the_recorded_bandwidth_reproduces_the_online_estimates(capsys, tmp_path):
    """--eso re-runs the paper's ESO (no modes' pull: a bag does not say the observer's arm model), so a run
    recorded on it is reproduced exactly; the default set's observer adds the pull (observer_modes)."""
    sim = run("robust_adrc", duration=2.0, observer_modes=0, omega0=250.0)
    bag = write_run(tmp_path / "paper_eso", sim)
    data = load_run(bag)
    offline = reestimate(data, 250.0, observer_b0(data), 1e-3)
    np.testing.assert_array_equal(offline, sim.est)
    est = analyze_json(capsys, bag, "--eso", "omega0=250")["runs"][0]["estimation"]
    assert est["online"] == {"omega0": [250.0], "x1": est["offline"][0]["x1"], "x2": est["offline"][0]["x2"],
                             "samples": sim.t.size}


def test_b0_option_replaces_the_recorded_b0(capsys, tmp_path, sim2):
    bag = write_run(tmp_path / "no_eso", sim2, omit=("eso/estimate",))
    code, _, err = analyze_cli(capsys, bag, "--eso", "omega0=250")
    assert code == 2 and "re-estimation needs b0: the bag has no eso/estimate; give --b0" in err
    est = analyze_json(capsys, bag, "--eso", "omega0=250", "--b0", "30")["runs"][0]["estimation"]
    assert est["b0"] == [30.0] and est["online"] is None


@pytest.mark.parametrize("args, message", [
    (("--eso", "150,200"), "--eso: expected omega0=LIST"),
    (("--eso", "omega0=150,x"), "--eso: omega0 values must be numbers"),
    (("--eso", "omega0=150,-1"), "--eso: omega0 must be finite and > 0 rad/s, got -1"),
    (("--b0", "40"), "--b0: only used with --eso"),
    (("--eso", "omega0=150", "--b0", "0"), "--b0: must be finite and > 0"),
])
def test_bad_options_are_refused_with_exit_2(capsys, bag10, args, message):
    code, out, err = analyze_cli(capsys, bag10, *args)
    assert code == 2 and out == "" and message in err


# --- report --------------------------------------------------------------------------------------------
def png_size(path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG and data[12:16] == b"IHDR", path
    return struct.unpack(">II", data[16:24])


def test_report_writes_markdown_and_valid_figures(capsys, tmp_path, bag10, sim2):
    other = write_run(tmp_path / "second", sim2)
    out_dir = tmp_path / "report"
    code, _, err = analyze_cli(capsys, bag10, other, "--report", out_dir, "--eso", "omega0=200,250")
    assert code == 0, err
    md = (out_dir / "report.md").read_text()
    for heading in ("## Runs", "## Table V", "### q_r", "### q_f2", "## Estimation",
                    "## Parameter changes", "## Figures: run10", "## Figures: second"):
        assert heading in md
    q_r = md.split("### q_r")[1].split("###")[0]
    assert "| run10 |" in q_r and "| second |" in q_r  # one table, a row per run
    assert "| 3.000 | /controller | Ks | 2.0 |" in md
    links = [line[line.index("(") + 1:-1] for line in md.splitlines() if line.startswith("![")]
    assert len(links) == 8
    for name in links:
        width, height = png_size(out_dir / name)
        assert width >= 800 and height >= 300 and (out_dir / name).stat().st_size > 10_000
    # and each run's arm as a Foxglove scene, linked: SceneUpdates at 30 frames per second of sample time
    scenes = sorted(line.rsplit("(", 1)[1][:-1] for line in md.splitlines() if line.startswith("3D scene"))
    assert scenes == ["run10_scene.mcap", "second_scene.mcap"]
    with (out_dir / "run10_scene.mcap").open("rb") as f:
        got = [(ch.topic, s.name, m.log_time) for s, ch, m in make_reader(f).iter_messages()]
    assert {(topic, name) for topic, name, _ in got} == {("/scene", "foxglove.SceneUpdate")}
    assert len(got) == pytest.approx(10.0 * 30, abs=2)  # the 10 s run


def test_report_marks_parameter_changes_and_law_switches(tmp_path, sim2, monkeypatch):
    bag = write_run(tmp_path / "marked", sim2, events=[Event(1000, "/controller", "Ks", 2.0)],
                    law_switch=(1500, "computed_torque"))
    saved = {}

    def keep(fig, path):
        saved[path.name] = fig

    monkeypatch.setattr(report_module, "save_figure", keep)
    from flexlink.analysis import analyze

    report_module.figures(analyze(load_run(bag)), "marked", tmp_path)
    fig = saved["marked_tracking.png"]
    for ax in fig.axes:
        xs = sorted(line.get_xdata()[0] for line in ax.get_lines() if len(line.get_xdata()) == 2)
        assert xs == [pytest.approx(1.0), pytest.approx(1.5)]
    texts = {t.get_text() for t in fig.axes[0].texts}
    assert texts == {"controller: Ks = 2", "law -> computed_torque"}


def test_report_skips_figures_of_absent_topics_and_says_so(capsys, tmp_path, sim2):
    bag = write_run(tmp_path / "bare", sim2, omit=("eso/estimate", "controller/status"))
    code, _, err = analyze_cli(capsys, bag, "--report", tmp_path / "r")
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "r").glob("*.png")) == ["bare_torque.png", "bare_tracking.png"]
    md = (tmp_path / "r" / "report.md").read_text()
    assert "disturbance figure skipped: no eso/estimate in the bag" in md
    assert "sliding figure skipped: no controller/status in the bag" in md


def test_report_directory_that_cannot_be_written_is_refused(capsys, tmp_path, bag10):
    blocker = tmp_path / "file"
    blocker.write_text("")
    code, _, err = analyze_cli(capsys, bag10, "--report", blocker / "sub")
    assert code == 2 and "--report" in err and "cannot write the report" in err


# --- refused bags ----------------------------------------------------------------------------------------
def copy_bag(bag, tmp_path):
    return shutil.copytree(bag, tmp_path / bag.name)


def test_a_required_topic_absent_is_refused(capsys, tmp_path, sim2):
    bag = write_run(tmp_path / "no_ref", sim2, omit=("reference",))
    code, out, err = analyze_cli(capsys, bag)
    assert code == 2 and out == ""
    assert "required topic reference (flexlink_msgs/msg/Reference) is not in the bag" in err
    assert "/joint_states" in err  # lists what the bag has


@pytest.mark.parametrize("make, message", [
    (lambda d: d, "not a bag (no metadata.yaml and no .mcap file)"),  # not "bag info recovers it"
    (lambda d: (d / "notes.txt").write_text("hello") and d / "notes.txt", "not a readable rosbag2 bag"),
    (lambda d: (d / "metadata.yaml").write_text("a: [") and d, "not a readable rosbag2 bag"),
    (lambda d: d / "absent", "no such bag"),
])
def test_not_a_bag_is_refused(capsys, tmp_path, make, message):
    target = make(tmp_path)
    code, _, err = analyze_cli(capsys, target)
    assert code == 2 and message in err and str(target) in err


def test_missing_metadata_is_refused_and_recovery_suggested(capsys, tmp_path, bag10):
    bag = copy_bag(bag10, tmp_path)
    (bag / "metadata.yaml").unlink()
    code, _, err = analyze_cli(capsys, bag)
    assert code == 2 and "missing metadata.yaml" in err and "flexlink bag info" in err


def test_truncated_mcap_is_refused_saying_what_is_readable(capsys, tmp_path, bag10):
    bag = copy_bag(bag10, tmp_path)
    mcap = bag / "run10.mcap"
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    code, _, err = analyze_cli(capsys, bag)
    assert code == 2
    assert "run10.mcap is truncated (no MCAP footer" in err and "nothing was analysed" in err
    assert "complete chunks hold /clock: " in err and "/joint_states: " in err
    assert f"flexlink bag info {bag} --recover NEW_BAG" in err


def chunks(bag):
    reader = open_reader(bag)
    try:
        return list(reader.storage.storages[0].chunks)
    finally:
        reader.close()


def damage(bag, chunk_index: int, at: int, data: bytes) -> None:
    """Overwrite bytes of a chunk's records (offset ``at`` into its stored data)."""
    chunk = chunks(bag)[chunk_index]
    path = next(bag.glob("*.mcap"))
    raw = bytearray(path.read_bytes())
    start = chunk.chunk_start_offset + 9 + 40 + len(chunk.compression) + at
    raw[start:start + len(data)] = data
    path.write_bytes(bytes(raw))


def test_a_damaged_chunk_is_refused_saying_what_was_read_and_skipped(capsys, tmp_path, bag10):
    bag = copy_bag(bag10, tmp_path)
    n = len(chunks(bag))
    damage(bag, 2, 0, b"\xff" * 16)  # the first message record of chunk 3: not a message any more
    code, _, err = analyze_cli(capsys, bag)
    assert code == 2
    assert f"chunk 3 of {n} (file offset" in err and "is damaged" in err
    read = err.split("Read before it: ")[1].split(" messages;")[0]
    counts = dict(item.split(": ") for item in read.split(", "))
    assert set(counts) == {"/joint_states", "/reference", "/eso/estimate", "/controller/status",
                           "/parameter_events", "/diagnostics"}
    assert 0 < int(counts["/joint_states"]) < 10001
    assert f"in this and the {n - 3} later chunks that hold them" in err


@pytest.mark.parametrize("path", ["indexed", "rosbags"])
def test_a_damaged_compressed_chunk_is_refused_on_either_read_path(capsys, tmp_path, sim10, monkeypatch,
                                                                   path):
    bag = write_run(tmp_path / "packed", sim10, compress=True)
    # the zstd frame header of chunk 2 (rosbags writes no chunk CRC, so damage inside a frame that still
    # decompresses goes unnoticed: the format cannot tell)
    damage(bag, 1, 0, b"\x00" * 8)
    if path == "rosbags":
        monkeypatch.setattr(raw_module, "McapReader", type("NotMcap", (), {}))
    code, _, err = analyze_cli(capsys, bag)
    assert code == 2 and "damaged" in err
    assert "not read: " in err
    if path == "rosbags":
        assert "/joint_states: " in err and "the last at " in err


def test_the_installed_command_prints_json_alone_on_stdout(tmp_path):
    flexlink = str(Path(sys.executable).with_name("flexlink"))
    done = subprocess.run([flexlink, "analyze", str(REFERENCE_BAG), "--json"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["runs"][0]["law"] == "robust_adrc"
    missing = subprocess.run([flexlink, "analyze", str(tmp_path / "nope")], capture_output=True, text=True,
                             timeout=120)
    assert missing.returncode == 2 and missing.stdout == ""
    assert missing.stderr.startswith("flexlink: error: ") and "no such bag" in missing.stderr


def test_bag_info_says_which_time_it_prints_and_a_closed_pipe_is_no_traceback(bag10):
    """It printed "duration: 23.6 s from 1797354588.1" for a 10 s simulated run: receive time, unlabelled."""
    flexlink = str(Path(sys.executable).with_name("flexlink"))
    done = subprocess.run([flexlink, "bag", "info", str(bag10)], capture_output=True, text=True, timeout=60)
    recorded = next(line for line in done.stdout.splitlines() if line.startswith("recorded:"))
    assert "s of wall-clock receive time, from " in recorded and " UTC (" in recorded
    reader_gone = subprocess.Popen([flexlink, "bag", "info", str(bag10)], stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True)
    reader_gone.stdout.close()  # the reader is gone before the first line: every write is EPIPE
    assert reader_gone.wait(timeout=60) == 141 and "Traceback" not in reader_gone.stderr.read()
