"""`armimic mock ...`: look at the mock world (preview PNGs) and check the robot-side replay."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import console.cli
from hal.mock.preview import write_preview
from hal.mock.tasks import TASKS


def register(subparsers: argparse._SubParsersAction) -> None:
    mock = subparsers.add_parser("mock", help="the simulated world (mock backends)")
    sub = mock.add_subparsers(dest="mock_command", metavar="MOCK_COMMAND", required=True)

    p = sub.add_parser("preview", help="write PNGs of both camera views during a scripted episode")
    console.cli.add_common(p)
    p.add_argument("--task", choices=TASKS, default="pickplace", help="mock world task")
    p.add_argument("--seed", type=int, default=0, help="mock world seed")
    p.add_argument("--out", required=True, type=Path, help="folder for the PNGs")
    p.add_argument("--moments", type=int, default=5, help="how many moments of the episode")
    p.add_argument("--show-robot", action="store_true", help="also draw the (virtual) robot")
    p.add_argument("--clutter", type=int, default=0, help="distractor boxes on the table")
    p.add_argument("--randomize-colors", action="store_true", help="random object colours")
    p.set_defaults(func=_preview)

    r = sub.add_parser("replay-check", help="scripted human episodes replayed on the mock robot")
    console.cli.add_common(r)
    r.add_argument("--task", choices=(*TASKS, "all"), default="all", help="mock world task")
    r.add_argument("--seeds", type=int, default=100, help="seeds 0..N-1")
    r.add_argument("--first-seed", type=int, default=0, help="world seed of the first episode")
    r.set_defaults(func=_replay_check)


def _preview(args: argparse.Namespace) -> int:
    if args.moments < 1:
        raise ValueError(f"--moments must be >= 1, got {args.moments}")
    files = write_preview(
        args.task, args.seed, args.out, args.moments, args.show_robot,
        clutter=args.clutter, randomize_colors=args.randomize_colors,
    )  # fmt: skip
    console.cli.emit(args, {"files": [str(f) for f in files]},
                     "\n".join(str(f) for f in files))  # fmt: skip
    return 0


def _replay_check(args: argparse.Namespace) -> int:
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    tasks = TASKS if args.task == "all" else (args.task,)
    from hal.mock.replay import replay_check

    report = replay_check(tasks, range(args.first_seed, args.first_seed + args.seeds))
    lines = [f"{'task':<10} {'seeds':>5} {'human ok':>9} {'robot ok':>9} {'rate':>6}"]
    for task, r in report.items():
        lines.append(f"{task:<10} {r.seeds:>5} {r.human_success:>9} "
                     f"{r.robot_success:>9} {r.robot_rate:>6.0%}")  # fmt: skip
        if r.failed_seeds:
            lines.append(f"  failed seeds: {list(r.failed_seeds)}")
    payload = {task: r.to_dict() for task, r in report.items()}
    console.cli.emit(args, payload, "\n".join(lines) + "\n" + json.dumps(payload))
    return 0 if all(r.robot_rate >= 0.95 for r in report.values()) else 1
