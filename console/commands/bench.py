"""`armimic bench <name>`: run a benchmark script from the checkout's bench/ folder.

Every ``bench/<name>.py`` that defines a top-level ``main(argv)`` becomes ``armimic bench <name>``
(underscores become dashes); its module docstring's first line is the help text. Arguments after
the name go to the script unchanged (``armimic bench feasibility --help`` shows the script's own
options); ``armimic bench --json NAME`` passes ``--json`` on as well, and scripts are expected to
honour it by printing only their JSON line. bench/ is not an installed package, so the scripts
are found next to this checkout and run with runpy; without a checkout the group is empty and
says so.
"""

from __future__ import annotations

import argparse
import ast
import runpy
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
    scripts = discover()
    bench = subparsers.add_parser(
        "bench",
        help="speed benchmarks (the scripts in bench/)",
        description="Benchmarks: " + (", ".join(scripts) or f"none found in {BENCH_DIR}"),
    )
    console.cli.add_common(bench)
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


def _run(args: argparse.Namespace) -> int:
    argv = list(args.script_args)
    if args.json and "--json" not in argv:
        argv.append("--json")
    path: Path = args.bench_path
    namespace = runpy.run_path(str(path), run_name=f"armimic_bench_{path.stem}")
    return int(namespace["main"](argv) or 0)
