"""The generated sections of docs/reliability.md and docs/benchmarks.md (tests/reports.py): each measuring
command replaces its own and keeps the rest of the file."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: the shared helpers
from reports import write_section  # noqa: E402


def test_each_command_replaces_its_own_section_and_keeps_the_others(tmp_path):
    doc = tmp_path / "reliability.md"
    write_section(doc, "campaign", "# Campaign\n\n70 of 70 pass")
    write_section(doc, "soak", "## Soak\n\n0 lost")
    write_section(doc, "campaign", "# Campaign\n\n69 of 70 pass")
    text = doc.read_text()
    assert "69 of 70" in text and "70 of 70" not in text and "0 lost" in text
    assert text.index("# Campaign") < text.index("## Soak")  # in place, not moved to the end
    write_section(doc, "soak", "## Soak\n\n2 lost")
    assert doc.read_text() == text.replace("0 lost", "2 lost")


def test_make_bench_writes_each_benchmark_s_figures_with_goal_baseline_commit_and_calibration(tmp_path,
                                                                                             monkeypatch):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import run

    def fake() -> None:  # a benchmark: what emit() gets from one
        run.emit("lockstep_realtime_factor", 13.3, "sim s / wall s", goal=">= 15", baseline=2.74, ratio=4.85,
                 cpu_ms_per_s="sim 990")

    monkeypatch.setitem(run.BENCHMARKS, "fake", fake)
    monkeypatch.setattr(run, "calibration_s", lambda: 0.5)
    doc = tmp_path / "benchmarks.md"
    doc.write_text("# Benchmarks\n\nBy make bench.\n")
    assert run.main(["fake", "--write", str(doc)]) == 0
    text = doc.read_text()
    assert text.startswith("# Benchmarks\n\nBy make bench.\n")  # the file's own text kept
    assert "`python tests/benchmarks/run.py fake`. Run " in text
    assert "calibration (1e7 pure-Python additions) 0.50 s before, 0.50 s after" in text
    row = "| `lockstep_realtime_factor` | 13.3 sim s / wall s | >= 15 | 2.74 | 4.85 | cpu_ms_per_s sim 990 |"
    assert row in text
    assert run.main(["fake", "--write", str(doc)]) == 0 and doc.read_text().count("### fake") == 1
