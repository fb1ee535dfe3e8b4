"""`armimic` as scripts use it: every command, found by walking the parser, answers bad input
under --json with one JSON error object whose ``code`` is the exit code, and no traceback."""

from __future__ import annotations

import argparse
import json
import os
from collections.abc import Iterator
from pathlib import Path

import pytest

import console.commands.bench as bench_cmd
from console.cli import ArgumentParser, build_parser, main, positive_int

ROOT = Path(__file__).resolve().parents[1]


def leaves(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """(command words, parser) of every command that runs something, groups' own parsers too."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if path:
        yield path, parser
    for sub in subs:
        for name, child in sub.choices.items():
            yield from leaves(child, (*path, name))


COMMANDS = list(leaves(build_parser()))
IDS = [" ".join(path) for path, _ in COMMANDS]


def options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if a.option_strings and a.dest != "help"]


def filled(parser: argparse.ArgumentParser) -> list[str]:
    """Arguments that satisfy ``parser``'s required options and positionals with harmless
    values (a command's own validation runs only after the data-folder check)."""
    words: list[str] = []
    for group in parser._mutually_exclusive_groups:
        if group.required:
            words += [group._group_actions[0].option_strings[-1], "x"]
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction) or a.dest == "help":
            continue
        value = str(next(iter(a.choices))) if a.choices else "1" if a.type is not None else "x"
        if a.option_strings and a.required:
            words += [a.option_strings[-1], value]
        elif not a.option_strings and a.nargs not in ("?", "*", argparse.REMAINDER):
            words.append(value)
    return words


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = int(exc.code or 0)
    out, err = capsys.readouterr()
    return rc, out, err


def one_json_error(rc: int, out: str, err: str) -> dict[str, object]:
    assert rc != 0, out
    assert "Traceback" not in err and "Traceback" not in out
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    payload = json.loads(lines[0])
    assert set(payload) >= {"error", "code"} and payload["code"] == rc and payload["error"]
    return payload


def test_the_walk_finds_every_command_module() -> None:
    tops = {path[0] for path, _ in COMMANDS}
    modules = {p.stem for p in (ROOT / "console" / "commands").glob("[a-z]*.py")}
    assert tops >= {"record", "replay", "episodes", "headset", "bench", "train"}
    assert len(tops) >= len(modules)  # every module registers at least one command


@pytest.mark.parametrize(("path", "parser"), COMMANDS, ids=IDS)
def test_unknown_option_is_one_json_error(path, parser, capsys) -> None:
    one_json_error(*run([*path, *filled(parser), "--no-such-option", "--json"], capsys))


@pytest.mark.parametrize(("path", "parser"), COMMANDS, ids=IDS)
def test_bad_option_values_are_one_json_error(path, parser, capsys) -> None:
    for a in options(parser):
        if a.nargs == 0:
            continue
        if a.choices:
            bad = "not-a-choice"
        elif a.type in (int, float, positive_int):
            bad = "not-a-number"
        else:
            continue
        argv = [*path, *filled(parser), a.option_strings[-1], bad, "--json"]
        payload = one_json_error(*run(argv, capsys))
        assert bad in str(payload["error"]), argv


DATA_COMMANDS = [(p, c) for p, c in COMMANDS if c.get_default("data_use") not in (None, "none")]


@pytest.mark.parametrize(("path", "parser"), DATA_COMMANDS,
                         ids=[" ".join(p) for p, _ in DATA_COMMANDS])  # fmt: skip
def test_a_file_as_data_dir_is_one_json_error(path, parser, tmp_path, capsys) -> None:
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    argv = [*path, *filled(parser), "--data-dir", str(not_a_folder), "--json"]
    payload = one_json_error(*run(argv, capsys))
    assert "is a file, not a folder" in str(payload["error"])


@pytest.mark.parametrize(("path", "parser"), COMMANDS, ids=IDS)
def test_every_option_has_help_text(path, parser) -> None:
    assert [a.option_strings for a in options(parser) if not a.help] == []


def test_help_shows_defaults(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["record", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "how many episodes to record (default: 1)" in out
    assert "(default: None)" not in out and "(default: False)" not in out


def test_version(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("armimic 0.")


def test_bad_threads_is_one_clear_line(capsys) -> None:
    for value in ("0", "-2", "many"):
        rc, _, err = run(["train", "--dataset", "d", "--out", "o", "--threads", value], capsys)
        assert rc == 2 and "Traceback" not in err and "--threads" in err
        payload = one_json_error(*run(["eval", "--checkpoint", "c", "--threads", value,
                                       "--json"], capsys))  # fmt: skip
        assert "--threads" in str(payload["error"])


def test_read_only_commands_create_no_folder(tmp_path, capsys) -> None:
    missing = tmp_path / "typo" / "data"
    for argv in (["episodes", "list"], ["episodes", "show", "x"], ["replay", "--all"]):
        payload = one_json_error(*run([*argv, "--data-dir", str(missing), "--json"], capsys))
        assert "does not exist" in str(payload["error"])
    assert not (tmp_path / "typo").exists()


def test_commands_that_only_read_a_missing_data_dir_create_nothing(tmp_path, capsys) -> None:
    missing = tmp_path / "typo" / "data"
    rc, out, _ = run(["calibrate", "list", "--data-dir", str(missing), "--json"], capsys)
    assert rc == 0 and json.loads(out)["calibrations"] == []
    rc, out, _ = run(["doctor", "--data-dir", str(missing), "--json"], capsys)
    disk = next(c for c in json.loads(out)["checks"] if c["name"] == "disk space")
    assert disk["status"] == "ok", disk
    assert not (tmp_path / "typo").exists()


def test_a_reader_that_leaves_early_gets_no_traceback(tmp_path) -> None:
    """`armimic ... | head -1`: the pipe closes before the output is written."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "console.cli", "calibrate", "list", "--data-dir", str(tmp_path),
         "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before the interpreter has even started
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert "Traceback" not in err


def test_data_dir_of_one_command_does_not_leak_into_the_next(tmp_path, capsys, monkeypatch) -> None:
    """main() sets $ARMIMIC_DATA_DIR for its workers; an in-process caller gets its own back
    (an earlier test's unwritable --data-dir made a later deploy test fail)."""
    monkeypatch.delenv("ARMIMIC_DATA_DIR", raising=False)
    run(["calibrate", "list", "--data-dir", str(tmp_path), "--json"], capsys)
    assert "ARMIMIC_DATA_DIR" not in os.environ
    monkeypatch.setenv("ARMIMIC_DATA_DIR", str(tmp_path / "mine"))
    run(["calibrate", "list", "--data-dir", str(tmp_path), "--json"], capsys)
    assert os.environ["ARMIMIC_DATA_DIR"] == str(tmp_path / "mine")


def test_replay_all_of_an_unknown_task_is_an_error(tmp_path, capsys) -> None:
    data = tmp_path / "data"
    data.mkdir()
    argv = ["replay", "--all", "--task", "UNKNOWN", "--data-dir", str(data), "--json"]
    payload = one_json_error(*run(argv, capsys))
    assert "task UNKNOWN" in str(payload["error"]) and "recorded tasks: none" in str(
        payload["error"])


def test_unwritable_data_dir_is_one_clear_line(tmp_path, capsys) -> None:
    """Root may write into any folder, whatever its mode, so as root the folder is one the
    kernel refuses to anyone (sysfs); other users meet the permission check itself."""
    if os.geteuid() == 0:
        folder, reason = Path("/sys/armimic-test-data"), "Operation not permitted"
    else:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o555)
        folder, reason = locked / "data", f"no write permission on {locked}"
    rc, out, err = run(["record", "--data-dir", str(folder)], capsys)
    assert rc == 2 and out == "" and "Traceback" not in err
    [line] = err.strip().splitlines()
    assert line.startswith("armimic record: error: ") and str(folder) in line and reason in line
    assert not folder.exists()


FAKE_BENCH = '''"""Measures a fake thing."""
import argparse, json

def main(argv):
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=1)
    a = p.parse_args(argv)
    print("metric  value")
    print(f"n       {a.n}")
    print(json.dumps({"n": a.n}))
    return 0
'''


@pytest.fixture
def fake_bench(tmp_path, monkeypatch):
    (tmp_path / "fake_thing.py").write_text(FAKE_BENCH)
    monkeypatch.setattr(bench_cmd, "BENCH_DIR", tmp_path)


@pytest.mark.parametrize("argv", [["bench", "--json", "fake-thing", "--n", "3"],
                                  ["bench", "fake-thing", "--n", "3", "--json"]])  # fmt: skip
def test_bench_json_prints_only_the_json_line_of_a_script_without_json(
    argv, fake_bench, capsys
) -> None:
    rc, out, err = run(argv, capsys)
    assert rc == 0 and out == '{"n": 3}\n'
    assert "metric  value" in err  # the table still reaches the operator, on stderr


def test_bench_json_bad_script_arguments_are_one_json_error(fake_bench, capsys) -> None:
    payload = one_json_error(*run(["bench", "--json", "fake-thing", "--n", "x"], capsys))
    assert payload["code"] == 2 and "fake_thing" in str(payload["error"])


def test_the_parser_class_is_everywhere() -> None:
    """JSON usage errors and the defaults formatter reach commands added later for free."""
    for _, parser in COMMANDS:
        assert isinstance(parser, ArgumentParser)


def test_another_broken_pipe_is_a_one_line_error_not_a_silent_exit(monkeypatch, capsys) -> None:
    """Only a closed stdout is the reader leaving (exit 141, silent); a device's or a worker's
    pipe breaking is an error to report."""
    from console import cli

    def boom(args):  # type: ignore[no-untyped-def]
        raise BrokenPipeError(32, "Broken pipe: the robot's control process went away")

    real = cli.build_parser

    def patched():  # type: ignore[no-untyped-def]
        parser = real()
        sub = next(a for a in parser._actions if a.dest == "command" or a.choices)
        sub.choices["doctor"].set_defaults(func=boom)
        return parser

    monkeypatch.setattr(cli, "build_parser", patched)
    code = cli.main(["doctor", "--json"])
    err = capsys.readouterr()
    assert code == 2
    line = json.loads((err.out or err.err).strip().splitlines()[-1])
    assert "control process went away" in line["error"]
