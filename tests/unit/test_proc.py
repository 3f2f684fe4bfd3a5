"""flexlink.proc: a stop signal raises KeyboardInterrupt and is remembered (node_main tells a signal that
pybind11 turned into a RuntimeError from a real error by it); SIGUSR1 dumps every thread's stack."""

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


HUNG = """
import os, signal, threading
from flexlink import proc
proc.install_signal_handlers()

entered = threading.Event()

def stuck_waiting_here():
    entered.set()
    threading.Event().wait()

threading.Thread(target=stuck_waiting_here, name="helper", daemon=True).start()
entered.wait()
os.kill(os.getpid(), signal.SIGUSR1)  # the dump, and the process goes on
print("still running", flush=True)
"""


def test_sigusr1_prints_every_threads_stack_and_the_process_goes_on():
    done = subprocess.run([sys.executable, "-c", HUNG], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout == "still running\n", done.stderr
    assert "stuck_waiting_here" in done.stderr and "Current thread" in done.stderr, done.stderr
