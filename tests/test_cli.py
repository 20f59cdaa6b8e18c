"""The hggd-sim command line: help on every option with its default, the task and policy
names listed, counts checked by flag, and error messages that say what is wrong."""

from __future__ import annotations

import argparse

import pytest
import trimesh
from conftest import ORACLE_FAST, SMALL_TASK

from hggd_sim import cli, cli_format
from hggd_sim.detectors.registry import available_policies, load_policy
from hggd_sim.errors import ConfigError
from hggd_sim.protocol.run import run_config
from hggd_sim.protocol.store import RunStore
from hggd_sim.task import available_tasks, load_task


def _parsers(parser: argparse.ArgumentParser, path: str = "hggd-sim"):
    """(command path, parser) for the parser and every sub-command under it."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{path} {name}")


def _options(parser: argparse.ArgumentParser):
    return [
        a for a in parser._actions if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))
    ]


def test_every_option_has_help_and_shows_its_default(monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")  # no line breaks inside hyphenated words
    parsers = list(_parsers(cli.build_parser()))
    assert len(parsers) == 1 + sum(len(commands) for _, commands in cli_format.COMMANDS) + 1  # + assets build
    with_default = 0
    for path, parser in parsers:
        text = parser.format_help()
        assert parser.description, path
        for action in _options(parser):
            name = action.option_strings[-1] if action.option_strings else action.dest
            assert action.help and len(action.help) > 8, f"{path} {name} has no help"
            help_string = cli_format.HelpFormatter(path)._get_help_string(action)
            default = action.default
            if default is not None and not isinstance(default, bool) and default != []:
                with_default += 1
                assert "default" in help_string, f"{path} {name} hides its default {default!r}"
                assert f"(default: {default})" in " ".join(text.split()), f"{path} {name}"
    assert with_default >= 25


def test_top_level_help_speaks_to_users_and_lists_tasks_and_policies(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")  # no line breaks inside hyphenated words
    with pytest.raises(SystemExit) as stop:
        cli.main(["-h"])
    text = " ".join(capsys.readouterr().out.split())
    assert stop.value.code == 0
    assert "``" not in text and ":mod:" not in text and ":func:" not in text
    assert text.index("Benchmark a grasp detector:") < text.index("Read the results:")
    for _, commands in cli_format.COMMANDS:
        for name, summary in commands:
            assert f"{name} {summary}" in text
    tasks, policies = available_tasks(), available_policies()
    assert {"pile", "packed"} <= set(tasks) and {"antipodal", "oracle", "random"} <= set(policies)
    assert "Tasks (tasks/*.toml, or give a .toml path): " + ", ".join(tasks) in text
    assert "Policies (policies/*.toml, or give a .toml path): " + ", ".join(policies) in text
    assert "Example:" in text and "hggd-sim run --task pile" in text
    with pytest.raises(SystemExit):
        cli.main(["run", "-h"])
    run_help = " ".join(capsys.readouterr().out.split())
    assert f"a name ({', '.join(tasks)}) or a .toml path (default: pile)" in run_help
    assert f"a name ({', '.join(policies)}) or a .toml path (default: {cli.DEMO_POLICY})" in run_help


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--out", "x", "--episodes"],
        ["experiment", "spec.toml", "--out", "x", "--episodes"],
        ["experiment", "spec.toml", "--out", "x", "--workers"],
        ["assets", "build", "--workers"],
        ["dataset", "--out", "x", "--scenes"],
        ["dataset", "--out", "x", "--views"],
        ["dataset", "--out", "x", "--workers"],
        ["dataset", "--out", "x", "--label-points"],
    ],
)
@pytest.mark.parametrize("value", ["0", "-1", "two"])
def test_a_count_below_one_is_refused_naming_the_flag(argv, value, capsys):
    with pytest.raises(SystemExit) as stop:
        cli.main([*argv, value])
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert f"argument {argv[-1]}: must be" in err and f"got '{value}'" in err


def test_seeds_ports_and_episode_lists_are_checked(capsys):
    for argv, flag in (
        (["run", "--out", "x", "--seed", "-3"], "--seed"),
        (["view", "f.rrd", "--web-port", "70000"], "--web-port"),
        (["diagnose", "d", "--object", "o", "--episodes", "1,x"], "--episodes"),
        (["assets", "build", "--timeout", "0"], "--timeout"),
    ):
        with pytest.raises(SystemExit):
            cli.main(argv)
        assert f"argument {flag}: must" in capsys.readouterr().err
    args = cli.build_parser().parse_args(["diagnose", "d", "--object", "o", "--episodes", "3, 0,7"])
    assert args.episodes == [3, 0, 7]


def test_an_unloadable_object_set_names_the_set_and_what_to_change(tmp_path, capsys):
    bad, good = tmp_path / "mm", tmp_path / "m"
    bad.mkdir()
    good.mkdir()
    trimesh.creation.box([50, 50, 80]).export(bad / "box_mm.obj")  # millimetres: 80 m across
    assert cli.main(["scene", "--objects", f"mesh-dir:{bad}", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert f"object set 'mesh-dir:{bad}': none of its 1 objects can be loaded" in err
    assert "80 m across" in err and "scene.objects or --objects" in err and "needed" not in err
    # One usable mesh is enough: the pile of 6-8 objects repeats it.
    trimesh.creation.box([0.05, 0.05, 0.08]).export(good / "box.obj")
    assert cli.main(["scene", "--objects", f"mesh-dir:{good}", "--out", str(tmp_path / "s")]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    count = int(line.split(": ")[1].split()[0])
    assert 6 <= count <= 8 and line.endswith("(" + ", ".join(["box"] * count) + ")")


def test_a_folder_holding_a_run_says_which_and_whether_resume_would_take_it(tmp_path, capsys):
    task_file = tmp_path / "small.toml"
    task_file.write_text(SMALL_TASK)
    out = tmp_path / "run"
    RunStore.open(out, run_config(load_task(task_file), load_policy(ORACLE_FAST), 5)).close()
    argv = ["run", "--task", str(task_file), "--policy", ORACLE_FAST, "--out", str(out), "--quiet"]

    assert cli.main([*argv, "--seed", "0"]) == 2
    err = capsys.readouterr().err
    assert f"{out} holds another run (task small, policy oracle-fast, seed 5, 0 episodes finished)" in err
    assert "which --resume would refuse: field 'seed': stored 5, requested 0" in err
    assert "pass --resume" not in err

    assert cli.main([*argv, "--seed", "5"]) == 2
    err = capsys.readouterr().err
    assert (
        f"{out} already holds this run (task small, policy oracle-fast, seed 5, 0 episodes finished)" in err
    )
    assert "pass --resume to continue it" in err


def test_config_errors_read_naturally_without_a_field(tmp_path, capsys):
    assert str(ConfigError("a.toml", "", "does not exist")) == "a.toml: does not exist"
    assert str(ConfigError("", "seed", "must be >= 0")) == "field 'seed': must be >= 0"
    assert str(ConfigError("a.toml", "seed", "must be >= 0")) == "a.toml: field 'seed': must be >= 0"
    missing = tmp_path / "none.toml"
    assert cli.main(["run", "--task", str(missing), "--out", str(tmp_path / "r")]) == 2
    assert capsys.readouterr().err.strip() == f"hggd-sim: error: {missing}: does not exist"
    broken = tmp_path / "broken.toml"
    broken.write_text("[scene\n")
    assert cli.main(["scene", "--task", str(broken), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert f"{broken}: is not valid TOML" in err and "field '" not in err
    assert cli.main(["run", "--task", "no-such-task", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert (
        "no task 'no-such-task'; available: " + ", ".join(available_tasks()) in err and "field '" not in err
    )
