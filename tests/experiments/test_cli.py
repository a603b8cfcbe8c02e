"""The command line: help for every option, one-line errors with exit status 2."""

import argparse
import re

import pytest

from experiments import cli, studies
from experiments.runner.outputs import TRIAL_OUTPUTS

COMMANDS = (*studies.names(), *cli.TOOLS)


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _command_parser(name: str) -> argparse.ArgumentParser:
    """The subparser of ``name`` with its options (the parser fills only the chosen command's)."""
    return _subparsers(cli.build_parser(name))[name]


def test_the_parser_lists_every_study_and_tool_and_fills_only_the_chosen_one():
    parser = cli.build_parser("demo")
    listed = _subparsers(parser)
    assert set(listed) == set(COMMANDS)
    assert len(listed["demo"]._actions) > 1 and [a.dest for a in listed["paper"]._actions] == ["help"]


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_of_every_command_has_help_with_its_default(name):
    for sub in (_command_parser(name),):
        text = sub.format_help()
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            flag = (action.option_strings or [action.dest])[-1]
            assert action.help and action.help.strip(), f"cartdock {name} {flag} has no help"
            if action.dest == "seed" and name in studies.names():
                continue  # a shared option whose default the help states in words
            default = action.default
            if action.option_strings and not (default is None or default is False or default == []):
                default = ",".join(map(str, default)) if isinstance(default, tuple) else default
                assert f"(default: {default})" in " ".join(text.split()), f"cartdock {name} {flag}: default not shown"


def test_the_top_level_help_describes_every_command_and_an_example():
    text = cli.build_parser().format_help()
    assert "CartDock" in text and cli.__doc__.splitlines()[0] not in text  # a description, not the docstring
    for command in COMMANDS:
        assert re.search(rf"^\s+{command}(\s|$)", text, re.M), command
    assert "examples:" in text and "cartdock paper --out" in text


@pytest.mark.parametrize("name", studies.names())
def test_a_studys_help_lists_every_file_it_writes(name):
    text = _command_parser(name).format_help()
    for output in (*TRIAL_OUTPUTS, *studies.get(name).outputs):
        assert f"  {output.pattern} " in text and output.what in " ".join(text.split()), output
    for option in ("--out", "--jobs", "--seed", "--backend", "--address", "--force", "--no-progress"):
        assert option in text, option


def test_train_options_have_help():
    sub = _command_parser("train")
    blank = [a.option_strings[-1] for a in sub._actions if a.option_strings and not (a.help or "").strip()]
    assert blank == []
    assert "(default: 1000000)" in " ".join(sub.format_help().split())


@pytest.mark.parametrize("argv, expected", [
    (["report", "/nonexistent/cartdock"], "/nonexistent/cartdock"),
    (["paper", "--out", "{file}/sub", "--quick"], "is not a directory"),
    (["paper", "--out", "{file}", "--quick"], "is not a directory"),
    (["report", "{file}"], "a_file"),
])
def test_bad_paths_give_one_line_and_exit_2(tmp_path, capsys, argv, expected):
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    argv = [arg.replace("{file}", str(a_file)) for arg in argv]
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("cartdock: error: ") and expected in lines[0], captured.err
    assert "Traceback" not in captured.err
    assert a_file.read_text() == "not a folder"


def test_traceback_flag_shows_the_exception(tmp_path):
    with pytest.raises(FileNotFoundError):
        cli.main(["--traceback", "report", str(tmp_path / "missing")])


def _with_command(monkeypatch, func) -> None:
    """``cartdock bench`` runs ``func`` instead."""
    from experiments.tools import commands

    monkeypatch.setattr(commands.Bench, "run", lambda self, args: func(args))


def test_a_bug_is_not_hidden_as_an_input_error(monkeypatch):
    def broken(args):
        raise RuntimeError("a bug")

    _with_command(monkeypatch, broken)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["bench", "--quick"])


def test_a_keyboard_interrupt_outside_a_study_exits_130(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    _with_command(monkeypatch, interrupted)
    assert cli.main(["bench", "--quick"]) == 130
    assert capsys.readouterr().err.strip() == "cartdock: interrupted"
