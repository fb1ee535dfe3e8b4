"""`armimic`: the command-line face of every library capability (the TUI calls the same functions).

Each module in ``console.commands`` defines ``register(subparsers)`` which adds one subcommand (or a
group) and sets ``func`` (``func(args) -> int``) on its parser. The CLI never imports textual.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

import console.commands as commands_pkg
from hal.errors import ConfigError, DeviceError


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage errors are one JSON line on stdout when the command line has --json
    (``main`` sets ``json_errors`` before parsing; every subcommand's parser is of this class)."""

    json_errors = False

    def error(self, message: str) -> NoReturn:
        if ArgumentParser.json_errors:
            print(json.dumps({"error": message, "command": self.prog, "usage": True}))
            sys.exit(2)
        super().error(message)


def fail(args: argparse.Namespace, message: str, code: int = 2) -> int:
    """Report an error of ``armimic <command>``: one JSON line on stdout with --json, else one
    line on stderr; returns ``code`` (2: bad input or setup)."""
    if getattr(args, "json", False):
        print(json.dumps({"error": message, "command": getattr(args, "command", None)}),
              flush=True)  # fmt: skip
    else:
        print(f"armimic {getattr(args, 'command', '')}: error: {message}", file=sys.stderr)
    return code


def add_common(parser: argparse.ArgumentParser) -> None:
    """Options every subcommand accepts."""
    parser.add_argument(
        "--data-dir",
        default=None,
        help="data folder (recordings, index, datasets, runs); default $ARMIMIC_DATA_DIR "
        "or the per-user data folder",
    )
    parser.add_argument("--json", action="store_true", help="print machine-readable JSON")


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="armimic",
        description="ARMimic console: collect AR robot demonstrations, train and deploy ACT"
        " policies.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands_pkg.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands_pkg.__name__}.{info.name}")
        module.register(sub)
    return parser


def emit(args: argparse.Namespace, payload: object, text: str) -> None:
    """Print ``payload`` as one JSON line with --json, else the human text."""
    if getattr(args, "json", False):
        print(json.dumps(payload, default=str))
    else:
        print(text)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ArgumentParser.json_errors = "--json" in argv
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    if getattr(args, "data_dir", None):
        os.environ["ARMIMIC_DATA_DIR"] = args.data_dir
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ConfigError, DeviceError, ValueError, FileNotFoundError, ImportError) as exc:
        return fail(args, str(exc))
    except KeyboardInterrupt:
        return fail(args, "interrupted", 130)


if __name__ == "__main__":
    sys.exit(main())
