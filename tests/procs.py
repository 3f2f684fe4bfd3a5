"""A subprocess whose merged output is read line by line on a thread, so tests wait for a line or an exit
instead of sleeping. Shared by tests/nodes and tests/ros (pytest's pythonpath includes tests/)."""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time

TIMEOUT_S = 60.0  # generous: discovery and JIT loading on a loaded 2-core CI machine can take seconds


class Proc:
    """A node process; its merged output is collected line by line on a thread."""

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        # own session: a signal sent to the test's process group cannot reach it, killpg reaches its children
        self.popen = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True, start_new_session=True)
        self.lines: list[str] = []
        self._printed = threading.Condition()  # a line was printed or the output ended
        self._done = False
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            with self._printed:
                self.lines.append(line)
                self._printed.notify_all()
        with self._printed:
            self._done = True
            self._printed.notify_all()

    def wait_for_line(self, text: str, timeout: float = TIMEOUT_S) -> str:
        """The first line the process printed, at any time so far, that contains ``text``: lines printed
        in another order than a test waits for them are all found (the process's threads decide it)."""
        end = time.monotonic() + timeout
        seen = 0
        with self._printed:
            while True:
                for line in self.lines[seen:]:
                    if text in line:
                        return line
                seen = len(self.lines)
                left = end - time.monotonic()
                if self._done or left <= 0:
                    break
                self._printed.wait(left)
        raise AssertionError(f"{text!r} not printed within {timeout} s; output:\n{''.join(self.lines)}")

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT (what Ctrl-C sends), then SIGKILL after ``timeout`` s; returns the exit code."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                return self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
        return self.popen.wait(timeout=timeout)

    def finish(self, timeout: float = TIMEOUT_S) -> int:
        """Wait for the process to exit by itself; returns the exit code."""
        return self.popen.wait(timeout=timeout)

    def kill(self) -> None:
        """SIGKILL the process and the session it leads (children included), if still running."""
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.popen.wait(timeout=10)

