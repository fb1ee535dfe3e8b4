"""`armimic bench <name>`: run a benchmark script from the checkout's bench/ folder.

Every ``bench/<name>.py`` that defines a top-level ``main(argv)`` becomes ``armimic bench <name>``
(underscores become dashes); its module docstring's first line is the help text. Arguments after
the name go to the script unchanged (``armimic bench feasibility --help`` shows the script's own
options). ``armimic bench --json NAME`` (or ``--json`` among the script's arguments) prints only
the script's JSON line on stdout, whatever the script's own options: the script runs without
``--json`` and every other line it prints goes to stderr as it comes (``JsonLineFilter``); a
failing script gives one JSON error object. bench/ is not an installed package, so the scripts
are found next to this checkout and run with runpy; without a checkout the group is empty and
says so.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import io
import json
import runpy
import sys
from pathlib import Path

import console.cli

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def _summary(tree: ast.Module) -> str:
    doc = ast.get_docstring(tree) or ""
    return doc.strip().split("\n")[0] if doc.strip() else "benchmark"


def _has_main(tree: ast.Module) -> bool:
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == "main":
            a = node.args
            return bool(a.posonlyargs or a.args or a.vararg)
    return False


def discover(bench_dir: Path = BENCH_DIR) -> dict[str, tuple[Path, str]]:
    """Subcommand name -> (script path, one-line help) for each script with ``main(argv)``."""
    found: dict[str, tuple[Path, str]] = {}
    if not bench_dir.is_dir():
        return found
    for path in sorted(bench_dir.glob("*.py")):
        if path.name.startswith("_"):
            continue
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        except (OSError, SyntaxError, UnicodeDecodeError):
            continue  # a broken script must not break the whole CLI; it just is not offered
        if _has_main(tree):
            found[path.stem.replace("_", "-")] = (path, _summary(tree))
    return found


def register(subparsers: argparse._SubParsersAction) -> None:
    scripts = discover(BENCH_DIR)
    bench = subparsers.add_parser(
        "bench",
        help="speed benchmarks (the scripts in bench/)",
        description="Benchmarks: " + (", ".join(scripts) or f"none found in {BENCH_DIR}"),
    )
    console.cli.add_common(bench, data="none")
    sub = bench.add_subparsers(dest="bench_command", metavar="BENCH")
    bench.set_defaults(func=lambda args: _none(args, scripts))
    for name, (path, summary) in scripts.items():
        # Every argument belongs to the script (its own --help documents them). argparse
        # cannot pass "-"-prefixed words through a REMAINDER that starts the list, so this
        # parser's options use "+" and nothing here looks like an option of its own; the
        # common options (--json, --data-dir) are therefore taken on the group or passed on.
        p = sub.add_parser(name, help=summary, add_help=False, prefix_chars="+")
        p.add_argument("script_args", nargs=argparse.REMAINDER, help="passed to the script")
        p.set_defaults(func=_run, bench_path=path)


def _none(args: argparse.Namespace, scripts: dict[str, tuple[Path, str]]) -> int:
    if not scripts:
        print(f"armimic bench: no benchmark scripts in {BENCH_DIR} (run from a checkout)")
        return 2
    for name, (_, summary) in scripts.items():
        print(f"  {name:<16} {summary}")
    return 2


class JsonLineFilter(io.TextIOBase):
    """A benchmark's stdout under --json: lines that are JSON objects are held (the last is the
    result), every other line goes to stderr as soon as it is complete."""

    def __init__(self) -> None:
        super().__init__()
        self.result: str | None = None
        self._partial = ""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        *lines, self._partial = (self._partial + text).split("\n")
        for line in lines:
            self._take(line)
        return len(text)

    def flush_partial(self) -> None:
        """Take a last line that ended without a newline."""
        if self._partial:
            self._take(self._partial)
            self._partial = ""

    def _take(self, line: str) -> None:
        try:
            is_result = isinstance(json.loads(line), dict)
        except ValueError:
            is_result = False
        if is_result:
            self.result = line
        else:
            print(line, file=sys.stderr, flush=True)


def _run(args: argparse.Namespace) -> int:
    argv = [a for a in args.script_args if a != "--json"]
    args.json = args.json or len(argv) < len(args.script_args)
    path: Path = args.bench_path
    if not args.json:
        return _call(path, argv)
    out = JsonLineFilter()
    try:
        with contextlib.redirect_stdout(out):
            rc = _call(path, argv)
    except SystemExit as exc:  # the script's own argparse rejected its arguments (on stderr)
        code = exc.code if isinstance(exc.code, int) else 2
        return console.cli.fail(args, f"bench {path.stem}: bad arguments (see stderr)", code or 2)
    out.flush_partial()
    if rc != 0 or out.result is None:
        why = f"exit code {rc}" if rc != 0 else "no JSON line printed"
        return console.cli.fail(args, f"bench {path.stem} failed: {why}", rc or 1)
    print(out.result, flush=True)
    return 0


def _call(path: Path, argv: list[str]) -> int:
    namespace = runpy.run_path(str(path), run_name=f"armimic_bench_{path.stem}")
    return int(namespace["main"](argv) or 0)
