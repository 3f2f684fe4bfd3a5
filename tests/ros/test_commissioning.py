"""Commissioning a rig end to end, rehearsed on a virtual rig that is not the model (flexlink_hw/README.md
section 9): an identification run of the shipped graph recorded, `flexlink identify` on its bag, and the
graph run again with the parameter file it wrote. The board is emulated (flexlink.hw.virtual); nothing
here is a hardware test.

The true rig differs from the model as the issue chooses: EI -25 %, zeta 0.01 instead of 0.03, I_M +15 %,
Beq x3, a 20 g payload. A hub-only law loses its first mode (a 25 s run rings up into a 24 mm limit cycle
at 1.5 Hz); the shipped graph's gains, which believe the data sheet, and the designed set hold it
(tests/unit/test_rig_gains.py certifies the shipped ones on a box of such rigs).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from harness import flexlink

from flexlink.analysis.load import load_run
from flexlink.identify.fit import arm_model, derived
from flexlink.params import validate

EXPERIMENT = Path(__file__).resolve().parents[2] / "flexlink_hw" / "params" / "identification.yaml"
TRUE_RIG = {"EI": 0.75 * 0.186, "zeta": 0.01, "I_M": 1.15 * 2.28e-3, "Beq": 3 * 0.004, "Mc": 0.02}


def _params(path, values: dict) -> str:
    path.write_text(yaml.safe_dump(values))
    return str(path)


def test_a_rig_unlike_its_model_is_identified_and_runs_on_the_gains_designed_for_it(ros_env, tmp_path):
    from flexlink.hw.bridge import CORE_PARAMS

    truth_file = _params(tmp_path / "true_rig.yaml", TRUE_RIG)
    rig = _params(tmp_path / "rig.yaml",
                  {"hardware_bridge": {"ros__parameters": {"virtual_truth": truth_file}}})
    excite = str(EXPERIMENT)
    bag = tmp_path / "identification"
    run = flexlink("launch", "virtual_robust_adrc", "--params-file", rig, "--params-file", excite,
                   "--duration", "20", "--record", str(bag), env=ros_env, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = _bridge_summary(run.stdout)
    assert summary["faults"] == 0, summary  # the tip stayed within tip_limit: the experiment is safe

    written = tmp_path / "identified.yaml"
    done = flexlink("identify", str(bag), "--json", "--write", str(written), env=ros_env, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    out = json.loads(done.stdout)
    got = {k: v["value"] for k, v in out["parameters"].items()}
    true = {**validate(CORE_PARAMS, {}), **TRUE_RIG}
    want = derived(arm_model(true))
    assert got["f1_clamped"] == pytest.approx(want["f1_clamped"], rel=0.01)
    assert got["zeta"] == pytest.approx(TRUE_RIG["zeta"], abs=0.005)
    assert got["b"] == pytest.approx(want["b"], rel=0.03)
    assert got["Beq"] == pytest.approx(TRUE_RIG["Beq"], rel=0.2)
    assert got["gauge_m_per_volt"] == pytest.approx(true["gauge_m_per_volt"], rel=0.02)
    design = out["design"]
    assert design["certified"] and design["controller"]["kf"] > 0 and design["eso"]["observer_modes"] == 1
    assert design["graph_gains"]["stable"]  # the shipped set, believing the data sheet, holds this rig too

    # the default move on the same rig with the identified parameters laid over the graph's
    bag2 = tmp_path / "commissioned"
    run = flexlink("launch", "virtual_robust_adrc", "--params-file", rig, "--params-file", str(written),
                   "--duration", "14", "--record", str(bag2), env=ros_env, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "ignored" not in run.stdout + run.stderr  # every node took every parameter of the file
    data = load_run(bag2)
    t = data.t - data.t[data.reference.present][0]
    after = t >= 10.0  # 2 s after the move (0 -> pi/4 rad in 5 s from t0 = 3 s)
    # a hub-only law rings this link up to 24 mm; designed, what is left is the encoder's count hunting
    # (peaks of q_f1 of 1.3 mm, hub within 2 counts)
    assert np.max(np.abs(data.q[after, 1])) < 4e-3
    assert abs(data.q[after, 0][-1] - np.pi / 4) < 0.01


def _bridge_summary(out: str) -> dict:
    line = next(line for line in out.splitlines() if "[hardware_bridge]: run summary" in line)
    return json.loads(line.split("run summary", 1)[1])
