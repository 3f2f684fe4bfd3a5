"""The docs cannot go stale silently: every `flexlink ...` command line in README.md and docs/*.md parses with
the CLI's own parser (a removed option or a renamed command fails here), and every relative link resolves.

Command lines are those of code blocks (``$ flexlink ...`` or ``flexlink ...``, continued with ``\\``):
each parses whole. An inline code span that starts with ``flexlink `` is a mention (``flexlink launch
--record``, a synopsis with placeholders): its subcommands must exist and each ``--option`` it names must
belong to them."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from flexlink.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "flexlink_hw" / "README.md"]


def _block_commands(text: str) -> list[str]:
    out, inside, pending = [], False, ""
    for line in text.splitlines():
        if line.startswith("```"):
            inside, pending = not inside, ""
            continue
        if not inside:
            continue
        line = pending + line.strip()
        if line.endswith("\\"):
            pending = line[:-1] + " "
            continue
        pending = ""
        cmd = line.split(" #", 1)[0].strip().removeprefix("$ ").strip().rstrip("&").strip()
        if re.match(r"flexlink [a-z]+( |$)", cmd):  # not an output line ("flexlink analyze: report ...")
            out.append(cmd)
    return out


def commands() -> list[tuple[str, str]]:
    return sorted({(path.relative_to(ROOT).as_posix(), cmd) for path in DOCS
                   for cmd in _block_commands(path.read_text())})


def mentions() -> list[tuple[str, str]]:
    return sorted({(path.relative_to(ROOT).as_posix(), span) for path in DOCS
                   for span in re.findall(r"`(flexlink [a-z][^`]*)`", path.read_text())})


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse keeps the subcommands in a private action
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def test_the_docs_hold_command_lines_to_check():
    found = commands()
    assert len(found) >= 30 and any(cmd.startswith("flexlink launch") for _, cmd in found)


@pytest.mark.parametrize("where, cmd", commands())
def test_a_documented_command_line_parses(where, cmd):
    args = shlex.split(cmd)[1:]
    try:
        build_parser().parse_args(args)
    except SystemExit as exc:
        pytest.fail(f"{where}: `{cmd}` does not parse (exit {exc.code})")


def _options(parser: argparse.ArgumentParser) -> set[str]:
    """The options of ``parser`` and of every subcommand under it (a synopsis lists alternatives: `topic
    list [-t] | echo TOPIC [--once]`)."""
    own = {o for action in parser._actions for o in action.option_strings}
    return own.union(*(_options(sub) for sub in _subparsers(parser).values()))


@pytest.mark.parametrize("where, span", mentions())
def test_a_mentioned_command_and_its_options_exist(where, span):
    parser = build_parser()
    words = span.split()[1:]
    assert words and words[0] in _subparsers(parser), f"{where}: `{span}` is no flexlink command"
    depth = 1 if re.search(r" \\?\| ", span) else len(words)  # alternatives: `topic list | echo ...`
    while depth and words and words[0] in (choices := _subparsers(parser)):
        parser, depth = choices[words.pop(0)], depth - 1
    options = [w.strip("[]()|\\,").split("=")[0] for w in words]
    if "--ros-args" in options:  # what follows is the node's (flexlink run passes it on)
        options = options[:options.index("--ros-args")]
    unknown = [o for o in options if o.startswith("--") and o not in _options(parser)]
    assert not unknown, f"{where}: `{span}` names options its command does not have: {unknown}"


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(path):
    broken = [target for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", path.read_text())
              if "://" not in target and not (path.parent / target).exists()]
    assert not broken, f"{path.name}: links to nothing: {broken}"
