"""The first minute with the CLI: output piped into ``head``, typos, bad numbers and folders refused
with one line and exit 2 before any work, no engine banner on the terminal, ``--help`` complete."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from harness.cli import main, parser


def harness(*argv: str, stdin=None, timeout=120) -> subprocess.CompletedProcess:
    """``harness argv`` in its own process (its real stdout and stderr)."""
    return subprocess.run([sys.executable, "-m", "harness.cli", *argv], capture_output=True, text=True,
                          timeout=timeout, stdin=stdin)


def usage_error(capsys, argv) -> str:
    """The stderr of a command that must stop with exit 2, checked to be one line."""
    try:
        code = main(argv)
    except SystemExit as exit_:
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_output_piped_into_head_ends_quietly():
    pipeline = subprocess.run(f"{sys.executable} -m harness.cli robots | head -3", shell=True, capture_output=True,
                              text=True, timeout=120)
    assert len(pipeline.stdout.splitlines()) == 3
    assert pipeline.stderr == "", pipeline.stderr  # no BrokenPipeError traceback, no "Exception ignored"


@pytest.mark.parametrize("argv, typo, suggestion", [
    (["compare", "--robots", "pnda"], "robot 'pnda'", "'panda'"),
    (["compare", "--engines", "pinocchio,mujoko"], "engine 'mujoko'", "'mujoco'"),
    (["compare", "--quantities", "mass_matirx"], "quantity 'mass_matirx'", "'mass_matrix'"),
    (["check", "x.urdf", "--modes", "algned"], "mode 'algned'", "'aligned'"),
])
def test_unknown_name_says_did_you_mean_and_exits_2(capsys, argv, typo, suggestion):
    err = usage_error(capsys, argv)
    assert f"unknown {typo} (did you mean {suggestion}" in err


def test_unknown_robot_does_not_dump_the_catalog(capsys):
    err = usage_error(capsys, ["compare", "--robots", "zzzz"])
    assert "harness robots" in err and "talos" not in err


@pytest.mark.parametrize("argv, option", [
    (["compare", "--timeout", "0"], "--timeout"),
    (["compare", "--timeout", "-1"], "--timeout"),
    (["check", "x.urdf", "--timeout", "nan"], "--timeout"),
    (["report", "--samples", "0"], "--samples"),
    (["compare", "--jobs", "0"], "--jobs"),
    (["identities", "--seed", "-1"], "--seed"),
    (["simulate", "--dt", "1,0"], "--dt"),
    (["simulate", "--duration", "inf"], "--duration"),
    (["bench", "--batch", "0"], "--batch"),
    (["compare", "--modes", ""], "--modes"),
])
def test_bad_numeric_options_exit_2_with_one_line(capsys, argv, option):
    assert option in usage_error(capsys, argv)


def test_output_folders_checked_before_any_work(capsys, tmp_path, monkeypatch):
    import harness.runner

    def no_work(*_, **__):
        raise AssertionError("the run started")

    monkeypatch.setattr(harness.runner, "run_tasks", no_work)
    a_file = tmp_path / "a_file"
    a_file.write_text("not a folder")
    assert "--cache" in usage_error(capsys, ["compare", "--cache", str(a_file)])
    assert "--out" in usage_error(capsys, ["report", "--out", str(a_file / "report"), "--cache", str(tmp_path)])
    err = usage_error(capsys, ["simulate", "--out", str(a_file)])
    assert "not a folder" in err and str(a_file) in err


def test_a_failed_write_leaves_the_previous_file(tmp_path, monkeypatch):
    from harness.report import files

    target = tmp_path / "report.md"
    target.write_text("the previous report")

    def fail(*_):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "replace", fail)
    with pytest.raises(files.OutputError, match="report.md: No space left on device"):
        files.write_text(target, "the new report")
    assert target.read_text() == "the previous report" and list(tmp_path.iterdir()) == [target]


def test_reference_added_to_the_engines_is_said(capsys, tmp_path):
    code = main(["compare", "--robots", "double_pendulum", "--engines", "pinocchio", "--samples", "2",
                 "--quantities", "mass_matrix", "--cache", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    assert code == 0
    added = "(the reference added: every engine is compared with it)"
    assert out.splitlines()[0] == f"engines: reference, pinocchio {added}"


def test_no_engine_banner_on_the_terminal(tmp_path):
    for argv in (["engines"], ["compare", "--robots", "double_pendulum", "--engines", "pybullet,dart", "--samples",
                               "2", "--quantities", "mass_matrix", "--cache", str(tmp_path)]):
        done = harness(*argv)
        assert done.returncode == 0, done.stderr
        assert "build time" not in done.stdout + done.stderr and "Warning" not in done.stdout + done.stderr, argv
    assert harness("compare", "--robots", "double_pendulum", "--engines", "pybullet,dart", "--samples", "2",
                   "--quantities", "mass_matrix", "--cache", str(tmp_path)).stderr == ""


def test_engine_messages_in_process_go_to_a_log(tmp_path):
    done = harness("simulate", "--robots", "double_pendulum", "--dt", "8", "--duration", "0.02", "--out", str(tmp_path))
    assert done.returncode == 0, done.stderr
    log = tmp_path / "engines.log"
    assert "WARNING" not in done.stderr and "build time" not in done.stderr
    assert done.stderr == (f"simulate: the engines printed {len(log.read_text().splitlines()) - 1} lines (banners, "
                           f"warnings) -> {log}\n" if log.exists() else "")


def test_refused_robot_is_one_line_without_site_packages(capsys, tmp_path):
    code = main(["compare", "--robots", "tiago", "--engines", "pinocchio", "--samples", "2", "--cache", str(tmp_path),
                 "--quiet"])
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("not compared")]
    assert code in (0, 1, 2)  # the verdict's code is the verdict's tests'; here only the lines
    assert len(lines) == 1 and "tiago reference, pinocchio" in lines[0] and "tiago.urdf" in lines[0], lines
    assert "site-packages" not in lines[0]


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


@pytest.mark.parametrize("command", sorted(_subcommands()))
def test_help_states_every_default(command):
    sub = _subcommands()[command]
    assert sub.description and len(sub.description) > 30, command
    for action in sub._actions:
        if action.option_strings and not isinstance(action, argparse._HelpAction):
            assert action.help and "default" in action.help, (command, action.option_strings)
    help_text = " ".join(sub.format_help().split())
    assert "Traceback" not in help_text and "%(" not in help_text


def test_top_level_help_lists_every_command():
    """``harness --help`` (every command's help line, %-formatted by argparse: a docstring's "25 %)" once
    raised ValueError there)."""
    text = parser().format_help()
    assert all(name in text for name in _subcommands())


def test_help_says_what_bench_and_compare_print():
    subs = _subcommands()
    assert "forward_dynamics" in subs["bench"].description
    assert "every engine pair" in subs["compare"].description
