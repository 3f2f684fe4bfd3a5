"""What the measuring commands put next to their figures and how they write them into docs/.

:func:`calibration_s` is the time of a fixed pure-Python loop, printed next to every absolute figure: these
machines' speed swings two- to fourfold within hours. :func:`write_section` lets several commands share one
generated file (docs/reliability.md: the fault campaign's table and the soak's figures), each replacing its
own section between markers and keeping the others'.
"""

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


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}: generated, do not edit -->", f"<!-- end of {name} -->"


def write_section(path: Path, name: str, text: str) -> None:
    """Put ``text`` into ``path`` as section ``name``: between its markers if the file has them, else at the
    end. What lies outside the section is kept as it was."""
    begin, end = _markers(name)
    block = f"{begin}\n{text.strip()}\n{end}\n"
    old = path.read_text() if path.exists() else ""
    if begin in old and end in old:
        head, rest = old.split(begin, 1)
        new = head + block + rest.split(end, 1)[1].removeprefix("\n")
    else:
        new = (old.rstrip() + "\n\n" if old.strip() else "") + block
    path.write_text(new)
