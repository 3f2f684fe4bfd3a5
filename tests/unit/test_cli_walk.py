"""A walk over every `flexlink` subcommand's parser, feeding each the wrong things a user types: every
refusal is exit 2 and one line naming what and why, never a traceback, never exit 0 (issue 14).

The cases are generated from the parser itself (flexlink.cli.build_parser): a numeric option added later is
walked without editing this file. Each bad value follows a command line that is otherwise valid, so the
refusal is the option's, before the command starts anything (no graph is needed: refused at parse time).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from flexlink.cli import build_parser, main
from flexlink.cli.args import port, positive_int

# the positionals that make each command line otherwise valid
VALID = {
    "run": ["flexlink_sim", "plant"],
    "launch": ["sim_robust_adrc"],
    "bag record": ["joint_states"],
    "bag info": ["/nonexistent"],
    "bag play": ["/nonexistent"],
    "analyze": ["/nonexistent"],
    "param": ["get", "/controller", "Ks"],
    "bridge": ["arm"],
    "topic info": ["/joint_states"],
    "topic echo": ["/joint_states"],
    "topic hz": ["/joint_states"],
    "topic bw": ["/joint_states"],
    "topic pub": ["/x", "std_msgs/msg/Float64"],
    "node info": ["/plant"],
}
# what a user mistypes for a number, by what the option takes
BAD_NUMBERS = {
    "float": ("nan", "-1", "abc", "inf"),
    "int": ("-1", "abc", "1.5"),
    "port": ("-1", "70000", "abc"),
}


def leaves(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(command words, parser) of every subcommand that takes no further subcommand."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, child in subs[0].choices.items():
        yield from leaves(child, (*path, name))


def kind(action: argparse.Action) -> str | None:
    """What a numeric option takes (BAD_NUMBERS' keys), or None for other options."""
    name = getattr(action.type, "__name__", "")
    if action.type is port:
        return "port"
    if action.type is int or action.type is positive_int:
        return "int"
    if name == "number" or action.type is float:
        return "float"
    return None


def numeric_cases():
    for path, parser in leaves(build_parser()):
        for action in parser._actions:
            if action.option_strings and (k := kind(action)) is not None:
                for bad in BAD_NUMBERS[k]:
                    argv = [*path, *VALID.get(" ".join(path), []), action.option_strings[-1], bad]
                    yield pytest.param(argv, action.option_strings[-1].lstrip("-"), id=" ".join(argv))


def refused(capsys, argv: list[str]) -> str:
    """The one line ``flexlink argv`` refused with (exit 2, nothing on stdout, no traceback)."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    out, err = capsys.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, (code, err)
    assert "Traceback" not in err and out == ""
    assert len(lines) == 1, err
    return lines[0]


def test_the_walk_covers_every_numeric_option():
    # every float option of every command is a finite, positive number or a non-negative offset: none is
    # left as a plain float that would take nan or -1 (a new option must choose its range)
    names = {case.values[1] for case in numeric_cases()}
    assert {"duration", "timeout", "rate", "spin-time", "magnification", "scene-rate", "view-port", "start",
            "jobs", "times", "window", "delay", "b0"} <= names
    for path, parser in leaves(build_parser()):
        for action in parser._actions:
            assert action.type is not float or action.option_strings == ["--b0"], (path, action.dest)


@pytest.mark.parametrize(("argv", "option"), list(numeric_cases()))
def test_a_bad_number_for_any_option_is_refused_naming_the_option(capsys, argv, option):
    line = refused(capsys, argv)
    assert option in line


@pytest.mark.parametrize("command", ["model", "simulate", "stability"])
@pytest.mark.parametrize(("word", "named"), [
    ("bogus=1", "bogus"),  # an unknown name: the known ones are listed
    ("L=abc", "L"),  # a value of the wrong type
    ("L=nan", "L"),
    ("L", "NAME=VALUE"),  # not a NAME=VALUE word
])
def test_a_bad_name_value_word_is_refused_naming_it(capsys, command, word, named):
    line = refused(capsys, [command, word])
    assert named in line
    if word == "bogus=1":
        assert "known" in line and "EI" in line


@pytest.mark.parametrize("command", ["simulate", "stability"])
@pytest.mark.parametrize("word", ["law=ladrc", "preset=paper"])
def test_an_option_typed_as_a_name_value_word_names_the_option(capsys, command, word):
    assert f"--{word.split('=')[0]}" in refused(capsys, [command, word])


@pytest.mark.parametrize(("argv", "named"), [
    (["launch", "no_such_graph"], "no_such_graph"),
    (["launch", "/nonexistent/graph.yaml"], "/nonexistent/graph.yaml"),
    (["launch", "sim_robust_adrc", "--mode", "sideways"], "mode"),
    (["launch", "sim_robust_adrc", "--layout", "flat"], "layout"),
    (["launch", "sim_robust_adrc", "--only", "planet"], "planet"),
    (["run", "no_such_pkg", "x"], "no_such_pkg"),
    (["run", "flexlink_sim", "no_such_exe"], "no_such_exe"),
    (["bag", "info", "/nonexistent"], "/nonexistent"),
    (["bag", "play", "/nonexistent"], "/nonexistent"),
    (["bag", "record", "no_such_topic"], "no_such_topic"),
    (["analyze", "/nonexistent"], "/nonexistent"),
    (["analyze", "--eso", "omega0=x", "/nonexistent"], "omega0"),
    (["bridge", "explode"], "explode"),
    (["param", "shout", "/controller"], "shout"),
    (["reproduce", "table9"], "table9"),
    (["stability", "--law", "pid"], "pid"),
    (["simulate", "--preset", "fast"], "fast"),
    (["topic", "sing"], "sing"),
])
def test_a_wrong_name_or_path_is_refused_naming_it(capsys, argv, named):
    assert named in refused(capsys, argv)


def test_a_file_that_is_not_a_bag_is_refused_naming_it(capsys, tmp_path: Path):
    text = tmp_path / "notes.txt"
    text.write_text("not a bag\n")
    for argv in (["bag", "info", str(text)], ["analyze", str(text)], ["bag", "play", str(tmp_path)]):
        assert str(text if argv[-1] == str(text) else tmp_path) in refused(capsys, argv)
