"""The paper's printed values (Tables II-VI, transcribed with their scale factors) and what is reproduced."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from flexlink.trajectory import TRAJECTORY_PARAMS

WHAT = ("table2", "table3", "table4", "table5", "table6", "fig8", "fig12")
TABLE_OF = {"table2": "II", "table3": "III", "table4": "IV", "table5": "V", "table6": "VI"}
COORDS = ("q_r", "q_f1", "q_f2")
PRESETS = ("paper", "default")

# the sweeps: the paper's columns, then ours beyond them (where chattering starts)
# Tables II and III print 13 cells under 12 column labels (0-20 or 0, 150, ..., 250): "No Tracking" and 12
# numbers. We read them as the text does ("above 260 the error started to increase"): No Tracking at 0-20,
# the numbers at 150 ... 260, the 260 label lost; 20 stands for the 0-20 column
OMEGA0_PAPER = (20.0, 150.0, 160.0, 170.0, 180.0, 190.0, 200.0, 210.0, 220.0, 230.0, 240.0, 250.0, 260.0)
OMEGA0_BEYOND = (280.0, 300.0, 350.0, 400.0)
KS_PAPER = (0.010, 0.012, 0.014, 0.016, 0.018, 0.020, 0.022, 0.024, 0.026, 0.194, 0.196, 0.198)
KS_BEYOND = (0.5, 1.0, 2.0)
KS_FIG4 = (0.002, 0.018, 0.198)  # the three curves of Fig. 4
OMEGA0_FIG3 = (20.0, 150.0, 250.0, 400.0)

UNCERTAIN: Mapping[str, float] = {"disturbance_std": 0.05, "seed": 1, "I_M": 0.023}
"""Table VI's f != f_hat, b != b_hat (module docstring)."""

_DEFAULTS = {s.name: s.default for s in TRAJECTORY_PARAMS}
CHATTER_WINDOW = 2.0  # s at the end of a run over which the torque's chatter is measured (the arm at rest)

# --- the paper's printed values ----------------------------------------------------------------------------
_NO_TRACKING = None  # Table II prints "No Tracking" for omega0 0-20, Table III for 0
PAPER: dict[str, Any] = {
    # Table II: RMSE(desired - measured) x 10^3 in rad; columns omega0 = 0-20 (printed as one), 150 ... 260
    "II": {
        "q_r": dict(
            zip(
                OMEGA0_PAPER,
                (
                    _NO_TRACKING,
                    183.2,
                    183.2,
                    183.1,
                    183.1,
                    183.1,
                    183.0,
                    183.0,
                    183.0,
                    182.9,
                    182.9,
                    182.8,
                    1267.7,
                ),
                strict=True,
            )
        ),
        "q_f1": dict(
            zip(
                OMEGA0_PAPER,
                (_NO_TRACKING, 8.7, 8.7, 8.7, 8.6, 8.6, 8.5, 8.5, 8.5, 8.5, 8.5, 8.4, 64.5),
                strict=True,
            )
        ),
        "q_f2": dict(
            zip(
                OMEGA0_PAPER,
                (_NO_TRACKING, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 1.4),
                strict=True,
            )
        ),
    },
    # Table III: RMSE(estimated - measured) of q_r in rad; columns omega0 = 0 (printed as 0), 150 ... 260
    "III": {
        "q_r": dict(
            zip(
                OMEGA0_PAPER,
                (
                    _NO_TRACKING,
                    31e-6,
                    24e-6,
                    19e-6,
                    15e-6,
                    12e-6,
                    5.3e-6,
                    12e-6,
                    7e-6,
                    5.1e-6,
                    3.5e-6,
                    1.1e-6,
                    0.28e-6,
                ),
                strict=True,
            )
        )
    },
    # Table IV: RMSE(desired - measured) in urad, omega0 = 250
    "IV": {
        "q_r": dict(
            zip(
                KS_PAPER,
                (35.48, 35.53, 35.49, 35.49, 35.25, 35.39, 35.56, 35.35, 35.60, 51.78, 50.02, 49.91),
                strict=True,
            )
        ),
        "q_f1": dict(
            zip(
                KS_PAPER,
                (77.74, 77.74, 77.75, 77.78, 77.88, 77.80, 77.81, 77.80, 77.89, 84.15, 84.45, 85.07),
                strict=True,
            )
        ),
        "q_f2": dict(
            zip(
                KS_PAPER,
                (1.640, 1.650, 1.650, 1.660, 1.660, 1.660, 1.680, 1.670, 1.680, 3.410, 3.180, 3.330),
                strict=True,
            )
        ),
    },
    # Table V (rad, %, s) and Table VI
    "V": {
        "robust_adrc": {
            "q_r": {"MAE": 9e-3, "RMSE": 4e-5, "OS": 0.0, "ST": 6.02, "SSE": 2e-4},
            "q_f1": {"MAE": 1.7e-2, "RMSE": 7e-5, "SSE": 1e-4},
            "q_f2": {"MAE": 4e-4, "RMSE": 1.7e-6, "SSE": 3e-5},
        },
        "ladrc": {
            "q_r": {"MAE": 0.9, "RMSE": 5e-1, "OS": 0.1, "ST": 6.4, "SSE": 3e-5},
            "q_f1": {"MAE": 6e-2, "RMSE": 1e-2, "SSE": 2e-5},
            "q_f2": {"MAE": 1e-3, "RMSE": 2e-4, "SSE": 1e-7},
        },
    },
    "VI": {
        "robust_adrc": {
            "q_r": {"MAE": 7e-3, "RMSE": 4e-5, "OS": 0.0, "ST": 6.02, "SSE": 2e-5},
            "q_f1": {"MAE": 1.6e-2, "RMSE": 7e-5, "SSE": 8e-4},
            "q_f2": {"MAE": 3e-4, "RMSE": 1.7e-6, "SSE": 4e-5},
        },
    },
}
TABLE_SCALE = {"II": 1e3, "III": 1.0, "IV": 1e6}  # printed value = RMSE in rad x scale
TABLE_UNIT = {"II": "x10^3 rad", "III": "rad", "IV": "urad"}
LAW_TITLE = {
    "robust_adrc": "robust ADRC",
    "ladrc": "traditional ADRC (ours: linear ADRC)",
    "computed_torque": "computed torque (Kp 80, Kd 20)",
}


