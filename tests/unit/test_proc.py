"""flexlink.proc: a stop signal raises KeyboardInterrupt and is remembered (node_main tells a signal that
pybind11 turned into a RuntimeError from a real error by it)."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = """
import os, signal
from flexlink import proc
proc.install_signal_handlers()
print(proc.stop_requested())
try:
    os.kill(os.getpid(), signal.SIGTERM)
    signal.pause()
except KeyboardInterrupt as exc:
    print(exc, proc.stop_requested())
"""


def test_a_stop_signal_interrupts_and_is_remembered():
    done = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["False", f"signal {15} True"]
