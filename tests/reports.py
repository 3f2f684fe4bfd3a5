"""What the measuring commands put next to their figures and how they write them into docs/.

:func:`calibration_s` is the time of a fixed pure-Python loop, printed next to every absolute figure: these
machines' speed swings two- to fourfold within hours. :func:`write_section` lets several commands share one
generated file (docs/reliability.md: the fault campaign's table and the soak's figures), each replacing its
own section between markers and keeping the others'.
"""

from __future__ import annotations

from pathlib import Path

from flexlink.provenance import calibration_s, commit, provenance  # noqa: F401 (the measuring commands')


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
