"""The generated sections of docs/reliability.md (tests/reports.py): each measuring command replaces its own
and keeps the rest of the file."""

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
