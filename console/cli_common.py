"""Helpers several ``armimic`` subcommands share: data-folder paths, the episode index, errors."""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Callable
from pathlib import Path

from console.cli import fail
from sessions.errors import SessionsError
from sessions.store import EpisodeStore, FileProblem


def resolve(path: str, base: Path) -> Path:
    """A bare name means a folder under ``base`` (datasets/ or runs/ in the data folder)."""
    p = Path(path).expanduser()
    return p if p.is_absolute() or p.parent != Path(".") or p.exists() else base / p


def guarded(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Turn a sessions error into one clear line on stderr and exit code 2."""

    @functools.wraps(fn)
    def run(args: argparse.Namespace) -> int:
        try:
            return fn(args)
        except SessionsError as exc:
            return fail(args, str(exc))

    return run


def open_store(args: argparse.Namespace) -> EpisodeStore:
    """The episode index of ``--data-dir``, its file problems and recoveries told on stderr."""
    store = EpisodeStore(args.data_dir)
    report_problems(store.problems)
    recovered = store.last_scan.recovered
    if recovered:
        print(f"recovered {len(recovered)} unfinished episode(s): {', '.join(recovered)}",
              file=sys.stderr)  # fmt: skip
    return store


def report_problems(problems: list[FileProblem]) -> None:
    for p in problems:
        print(f"warning: {p.path}: {p.reason}; skipped", file=sys.stderr)
