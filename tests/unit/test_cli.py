"""`flexlink model` and `flexlink simulate`: output contracts and exit codes."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flexlink.cli import main
from flexlink.model import TABLE_I, ArmModel


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_model_json_has_the_modal_data_of_table_i(capsys):
    code, out, _ = run_cli(capsys, "model", "--json")
    assert code == 0
    data = json.loads(out)
    m = ArmModel(TABLE_I)
    for key in ("lambda", "omega_clamped", "omega_free", "b", "M", "K"):
        assert key in data
    assert data["lambda"] == pytest.approx(list(m.lam))
    assert data["b"] == pytest.approx(m.b)
    assert len(data["M"]) == 3 and len(data["K"][0]) == 3
    assert data["a2_paper_band"] is False


def test_model_takes_parameters_and_prints_a_table(capsys):
    code, out, _ = run_cli(capsys, "model", "Mc=0", "Ic=0", "rc=0", "modes=3")
    assert code == 0
    assert "1.875104" in out and "4.694091" in out and "7.854757" in out  # cantilever roots, no payload
    assert "does NOT contain b" in out


@pytest.mark.parametrize("arg", ["L=0", "EI=-1", "rho=0", "Mc=-0.1", "I_M=nan", "modes=0"])
def test_model_refuses_non_physical_values_with_exit_2_naming_the_parameter(capsys, arg):
    code, out, err = run_cli(capsys, "model", arg)
    assert code == 2 and out == ""
    assert arg.split("=")[0] in err


def test_model_refuses_unknown_names_and_malformed_words(capsys):
    assert run_cli(capsys, "model", "mass=1")[0] == 2
    code, _, err = run_cli(capsys, "model", "Mc")
    assert code == 2 and "NAME=VALUE" in err


def test_simulate_json_has_the_table_v_metrics(capsys):
    code, out, _ = run_cli(capsys, "simulate", "--law", "ladrc", "--duration", "2", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["law"] == "ladrc"
    assert set(data["metrics"]) == {"q_r", "q_f1", "q_f2"}
    assert set(data["metrics"]["q_r"]) == {"MAE", "RMSE", "OS", "ST", "SSE"}
    assert data["metrics"]["q_f1"]["OS"] is None
    assert all(math.isfinite(v) for v in (data["metrics"]["q_r"]["MAE"], data["metrics"]["q_r"]["RMSE"]))


def test_simulate_refuses_bad_values_with_exit_2(capsys):
    code, out, err = run_cli(capsys, "simulate", "Ks=-1")
    assert code == 2 and out == "" and "Ks" in err


@pytest.mark.parametrize("argv, option", [
    (("simulate", "law=ladrc"), "--law ladrc"),
    (("simulate", "preset=paper"), "--preset paper"),
    (("stability", "law=ladrc"), "--law ladrc"),
])
def test_an_option_given_as_a_parameter_is_refused_naming_the_option(capsys, argv, option):
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and out == "" and option in err and "Traceback" not in err


def test_lambda_is_the_parameters_name_everywhere(capsys):
    """The ROS parameter, simulate and stability take lambda (the core's keyword is lam, a Python keyword
    forbidding the name); an unknown name lists lambda among the known ones."""
    _, by_lambda, _ = run_cli(capsys, "simulate", "--duration", "0.5", "--json", "lambda=20")
    _, by_lam, _ = run_cli(capsys, "simulate", "--duration", "0.5", "--json", "lam=20")
    _, default, _ = run_cli(capsys, "simulate", "--duration", "0.5", "--json")
    assert json.loads(by_lambda) == json.loads(by_lam) != json.loads(default)
    code, _, err = run_cli(capsys, "simulate", "lamda=20")
    assert code == 2 and "lambda," in err and " lam," not in err


def test_stability_exits_3_on_an_unstable_verdict(capsys):
    stable, _, _ = run_cli(capsys, "stability", "--json")
    unstable, out, _ = run_cli(capsys, "stability", "--preset", "paper", "--json")  # A2 fails (README)
    assert (stable, unstable) == (0, 3) and json.loads(out)["stable"] is False


def test_installed_entry_point_runs():
    exe = Path(sys.executable).with_name("flexlink")
    assert exe.exists(), "make setup installs the flexlink command into the venv"
    done = subprocess.run([str(exe), "model", "--json"], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["b"] == pytest.approx(ArmModel(TABLE_I).b)


def test_the_cli_loads_no_arm_model_until_a_command_needs_it():
    # the arm model compiles with numba (0.9 s here): `flexlink --help`, `bag info` and the ROS commands
    # must not pay for it at start-up
    probe = ("import sys, flexlink.cli; "
             "print(sorted(m for m in ('numba', 'flexlink.model.arm') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


@pytest.mark.parametrize("mode, says", [("lockstep", "any missing one was lost"),
                                        ("realtime", "did not answer in time count too")])
def test_a_recording_s_summary_says_what_missing_means_in_its_mode(capsys, mode, says):
    from flexlink.cli.graph import _close_recording

    class Recorder:  # what _close_recording reads of flexlink.ros.tools.recorder.Recorder
        path = "bags/x"

        def settle(self) -> None: ...

        def close(self) -> None: ...

        def loss_report(self):
            return [("/joint_states", 9990, 10000), ("/rosout", 12, None)]

    _close_recording(Recorder(), mode)
    err = capsys.readouterr().err
    assert "/joint_states                    9990 of 10000 expected, 10 missing" in err
    assert "missing in total: 10 (" in err and says in err and ("lockstep" in err) == (mode == "lockstep")
