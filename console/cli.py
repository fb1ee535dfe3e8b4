"""`armimic`: the command-line face of every library capability (the TUI calls the same functions).

Each module in ``console.commands`` defines ``register(subparsers)`` which adds one subcommand (or a
group) and sets ``func`` (``func(args) -> int``) on its parser. The CLI never imports textual.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import json
import logging
import os
import pkgutil
import select
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Literal, NoReturn

import console.commands as commands_pkg
from hal.errors import ConfigError, DeviceError
from sessions.errors import SessionsError
from sessions.paths import data_dir

log = logging.getLogger("armimic.cli")

#: How a command uses the data folder: ``write`` (may create it), ``read`` (must find it, never
#: creates it), ``none`` (does not touch it). ``main`` checks --data-dir accordingly before the
#: command runs, so a bad folder is one clear error and not a traceback from deep inside.
DataUse = Literal["write", "read", "none"]


def error_payload(message: str, code: int, command: str | None) -> dict[str, object]:
    """The JSON object every ``armimic`` error prints under --json; ``code`` is the exit code."""
    return {"error": message, "code": code, "command": command}


class HelpFormatter(argparse.HelpFormatter):
    """Help that ends each option's text with its default, unless the text already tells it or
    there is none to tell (None, False, an empty string or list)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        default = action.default
        if (
            not action.option_strings
            or default is None
            or default is False
            or default == argparse.SUPPRESS
            or (isinstance(default, str | list) and not default)
            or "default" in text.lower()
        ):
            return action.help
        return f"{text} (default: %(default)s)"


class ArgumentParser(argparse.ArgumentParser):
    """argparse whose usage errors are one JSON line on stdout when the command line has --json
    (``main`` sets ``json_errors`` before parsing); every subcommand's parser is of this class and
    shows defaults in its help (``HelpFormatter``)."""

    json_errors = False

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def error(self, message: str) -> NoReturn:
        if ArgumentParser.json_errors:
            print(json.dumps({**error_payload(message, 2, self.prog), "usage": True}))
            sys.exit(2)
        super().error(message)


def fail(args: argparse.Namespace, message: str, code: int = 2) -> int:
    """Report an error of ``armimic <command>``: one JSON object on stdout with --json
    (``error_payload``), else one line on stderr; returns ``code`` (2: bad input or setup,
    1: the command failed, 130: interrupted)."""
    command = f"armimic {args.command}" if args.command else "armimic"
    if args.json:
        print(json.dumps(error_payload(message, code, command)), flush=True)
    else:
        print(f"{command}: error: {message}", file=sys.stderr)
    return code


def positive_int(text: str) -> int:
    """argparse type of a count such as --threads: an integer of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not a positive count (at least 1)")
    return value


def add_common(parser: argparse.ArgumentParser, *, data: DataUse = "write") -> None:
    """Options every subcommand accepts; ``data`` says how the command uses the data folder."""
    parser.add_argument(
        "--data-dir",
        default=None,
        help="data folder (recordings, index, datasets, runs); default $ARMIMIC_DATA_DIR "
        "or the per-user data folder",
    )
    parser.add_argument("--json", action="store_true", help="print machine-readable JSON")
    parser.set_defaults(data_use=data)


def version() -> str:
    """The installed distribution's version (``pip install`` wrote it)."""
    try:
        return importlib.metadata.version("armimic")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def data_dir_problem(override: str | None, use: DataUse) -> str | None:
    """What is wrong with the data folder for a command that uses it as ``use``, or None.

    Creates nothing: a writer needs the folder, or its nearest existing parent, to be a folder
    it may write into; a reader needs the folder to exist."""
    if use == "none":
        return None
    root = data_dir(override, create=False)
    existing = next(p for p in (root, *root.parents) if p.exists())
    if not existing.is_dir():
        return f"data folder {root}: {existing} is a file, not a folder (check --data-dir)"
    if use == "read" and existing != root:
        return (f"data folder {root} does not exist: nothing was recorded there "
                "(check --data-dir or $ARMIMIC_DATA_DIR)")  # fmt: skip
    if use == "write" and not os.access(existing, os.W_OK | os.X_OK):
        return f"data folder {root} cannot be written: no write permission on {existing}"
    return None


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="armimic",
        description="ARMimic console: collect AR robot demonstrations, train and deploy ACT"
        " policies.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-vv: debug, and tracebacks of internal errors)")
    parser.add_argument("--version", action="version", version=f"armimic {version()}")
    # What commands without add_common read (main, fail); a subcommand's own values override.
    parser.set_defaults(command=None, func=None, json=False, data_dir=None, data_use="none")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands_pkg.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands_pkg.__name__}.{info.name}")
        module.register(sub)
    return parser


def emit(args: argparse.Namespace, payload: object, text: str) -> None:
    """Print ``payload`` as one JSON line with --json, else the human text."""
    if args.json:
        print(json.dumps(payload, default=str))
    else:
        print(text)


def _stdout_gone() -> bool:
    """True when stdout is a pipe whose reader has left. A failed print may have dropped what
    it buffered, so a second flush can succeed: the pipe itself is asked too (poll reports
    POLLERR on a pipe's write end once it has no reader)."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        return True
    except (OSError, ValueError):
        pass
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLOUT)
        return any(ev & select.POLLERR for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows), stdout not a file
        return False


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ArgumentParser.json_errors = "--json" in argv
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    if args.func is None:
        parser.print_help()
        return 2
    problem = data_dir_problem(args.data_dir, args.data_use)
    if problem:
        return fail(args, problem)
    previous = os.environ.get("ARMIMIC_DATA_DIR")
    if args.data_dir:  # worker processes and a DDP relaunch inherit it
        os.environ["ARMIMIC_DATA_DIR"] = args.data_dir
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError as exc:
        if _stdout_gone():  # `armimic ... | head`: the reader of stdout left; no traceback
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 141
        return fail(args, _describe(exc))  # another pipe (a device's, a worker's) broke
    except (ConfigError, DeviceError, SessionsError, ValueError, OSError, ImportError) as exc:
        return fail(args, _describe(exc))
    except KeyboardInterrupt:
        return fail(args, "interrupted", 130)
    except Exception as exc:  # a bug, not bad input: still one line (-vv logs the traceback)
        log.debug("internal error", exc_info=True)
        return fail(args, f"internal error: {type(exc).__name__}: {exc} (-vv for the traceback)", 1)
    finally:  # a caller in the same process (a script, the tests) keeps its own data folder
        if previous is None:
            os.environ.pop("ARMIMIC_DATA_DIR", None)
        else:
            os.environ["ARMIMIC_DATA_DIR"] = previous


def _describe(exc: BaseException) -> str:
    """An OSError names its file and reason ("cannot write /x: Permission denied")."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{Path(exc.filename)}: {exc.strerror}"
    return str(exc)


if __name__ == "__main__":
    sys.exit(main())
