"""The terminal status line (flexlink.progress): drawn in place on a terminal, lifted around other output,
absent when the stream is not a terminal."""

from __future__ import annotations

import io

from flexlink.progress import CLEAR, StatusLine, Ticker, eta_text


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_status_is_redrawn_in_place_and_lifted_around_log_lines():
    term = Terminal()
    status = StatusLine("run", term)
    out = status.wrap(term)
    status.show("1.0/10 s")
    print("[sim] a log line", file=out)  # print writes the text, then "\n", separately
    status.show("2.0/10 s")
    status.clear()
    assert term.getvalue() == (
        f"{CLEAR}run: 1.0/10 s"
        f"{CLEAR}[sim] a log line\n"  # the status taken off, the line written whole (no erase inside it)
        f"{CLEAR}run: 1.0/10 s"  # and put back under it
        f"{CLEAR}run: 2.0/10 s"
        f"{CLEAR}"
    )


def test_a_status_waits_while_other_output_has_written_part_of_a_line():
    term = Terminal()
    status = StatusLine("run", term)
    out = status.wrap(term)
    out.write("partial")
    status.show("3.0 s")  # not drawn into the middle of that line
    out.write(" end\n")
    assert term.getvalue() == f"partial end\n{CLEAR}run: 3.0 s"


def test_nothing_is_written_when_the_stream_is_not_a_terminal():
    pipe = io.StringIO()
    status = StatusLine("run", pipe)
    assert status.wrap(pipe) is pipe and not status.active
    status.show("1.0 s")
    status.clear()
    ticker = Ticker(status, lambda: "never", period=0.01)
    ticker.stop()
    assert pipe.getvalue() == ""


def test_eta_text_gives_the_rate_and_the_time_left():
    assert eta_text(3.0, 10.0, 2.0) == "3.0/10 s, 2.00x real time, ETA 4 s"
    assert eta_text(3.0, None, 0.5) == "3.0 s, 0.50x real time"
    assert eta_text(0.0, 10.0, None) == "0.0/10 s"
