"""Where a generated figure comes from: the commit of the checkout, the date, and the machine's speed (the
time of a fixed pure-Python loop: the machines this is measured on swing two- to fourfold within hours)."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path


def calibration_s() -> float:
    """Wall time [s] of a fixed pure-Python loop (1e7 additions)."""
    start = time.perf_counter()
    total = 0
    for k in range(10_000_000):
        total += k
    return time.perf_counter() - start


def commit() -> str:
    """The checkout's commit (short hash, '+' if the tree has changes), or 'unknown' outside git."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return rev + ("+" if dirty else "")


def provenance(calibrations: tuple[float, float]) -> str:
    """When, on what and on how fast a machine a generated section was measured: its first sentence."""
    before, after = calibrations
    return (f"Run {time.strftime('%Y-%m-%d %H:%M', time.gmtime())} UTC on commit {commit()}, "
            f"{os.cpu_count()} cores; calibration (1e7 pure-Python additions) {before:.2f} s before, "
            f"{after:.2f} s after.")
