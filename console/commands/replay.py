"""`armimic replay`: replay recorded joint trajectories on a robot and report task success."""

from __future__ import annotations

import argparse
import json

from console.cli import add_common, emit, fail
from console.cli_common import guarded, open_store
from sessions.episode import LABELS
from sessions.replay import ROBOTS, ReplayResult, replay_file, replay_set


def _line(r: ReplayResult) -> str:
    outcome = {True: "success", False: "failed", None: "done (judge success yourself)"}[r.success]
    extra = f" — {r.error}" if r.error else ""
    return f"{r.id}: {outcome}, {r.steps} commands over {r.duration_s:.1f} s{extra}"


@guarded
def cmd_replay(args: argparse.Namespace) -> int:
    if args.all == bool(args.episode):
        return fail(args, "give one EPISODE id, or --all (with --task)")
    with open_store(args) as store:
        if args.episode:
            if args.all is False and args.robot != "mock" and args.hal is None:
                return fail(args, "--robot ur needs --hal CONFIG with [hal.robot] type = 'ur'")
            rec = store.get(args.episode)
            r = replay_file(store.file_path(rec), args.robot, args.hal)
            emit(args, r.to_dict(), _line(r))
            return 0 if r.success is not False else 1
        if args.robot != "mock":
            return fail(args, "--all replays on the mock world only")
        if not store.episodes(task=args.task, label=args.label):
            tasks = sorted({r.task for r in store.episodes()})
            return fail(args, f"no episodes to replay (task {args.task or 'any'}, label "
                              f"{args.label or 'any'}); recorded tasks: "
                              f"{', '.join(tasks) or 'none'}")  # fmt: skip

        def progress(r: ReplayResult) -> None:
            if args.json:
                print(json.dumps({"progress": r.to_dict()}), flush=True)
            else:
                print(_line(r), flush=True)

        s = replay_set(store, task=args.task, label=args.label, on_result=progress)
    rate = "n/a" if s.rate is None else f"{100 * s.rate:.1f} %"
    text = (
        f"replay success {rate}: {sum(bool(r.success) for r in s.results)}/{len(s.results)}"
        f" ({args.task or 'all tasks'}, label {args.label or 'any'}); skipped {len(s.skipped)}"
    )
    emit(args, {"task": args.task, "label": args.label, **s.to_dict()}, text)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("replay", help="replay episodes on a robot; success rate on mock")
    p.add_argument("episode", nargs="?", help="episode id or unique prefix")
    p.add_argument("--robot", choices=ROBOTS, default="mock", help="robot to replay on")
    p.add_argument("--hal", default=None, metavar="CONFIG", help="HAL TOML for --robot ur")
    p.add_argument("--all", action="store_true", help="replay every episode (of --task)")
    p.add_argument("--task", default=None, help="with --all: only episodes of this task")
    p.add_argument(
        "--label",
        choices=LABELS,
        default=None,
        help="with --all: only episodes with this label (e.g. success)",
    )
    add_common(p, data="read")
    p.set_defaults(func=cmd_replay)
