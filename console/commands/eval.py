"""`armimic eval`: closed-loop rollouts of a policy in the mock world."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING

from console.cli import add_common, emit, positive_int
from console.cli_common import resolve
from sessions.paths import data_dir, runs_dir

if TYPE_CHECKING:
    from learning.eval import Rollout


def run(args: argparse.Namespace) -> int:
    import torch

    from learning.checkpoint import read_tasks
    from learning.deploy.loop import DeployConfig
    from learning.eval import evaluate

    torch.set_num_threads(args.threads)
    root = data_dir(args.data_dir, create=False)  # eval only reads
    run_dir = resolve(args.checkpoint, runs_dir(root))
    trained = read_tasks(run_dir)
    if args.task is not None and trained and args.task not in trained:
        print(f"warning: {run_dir.name} was trained on {', '.join(trained)} episodes; "
              f"evaluating it on {args.task}", file=sys.stderr, flush=True)  # fmt: skip

    def show(i: int, r: Rollout) -> None:
        line = {
            "rollout": i,
            "seed": r.seed,
            "success": r.success,
            "time_s": r.time_s,
            "end": r.end,
        }
        print(
            json.dumps(line)
            if args.json
            else f"rollout {i} seed {r.seed}: {r.end} after {r.time_s:.1f} s",
            file=sys.stderr,
            flush=True,
        )

    result = evaluate(
        run_dir,
        args.task,
        args.rollouts,
        args.seed,
        args.max_time,
        show,
        actions=args.actions,
        config=DeployConfig(synchronous=True, ensemble_m=args.ensemble_m),
    )
    mt = result.mean_time_s
    emit(
        args,
        result.to_dict(),
        f"success {result.success_rate:.0%} over {result.rollouts} rollouts"
        + (f", mean time {mt:.1f} s" if mt is not None else ""),
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="closed-loop rollouts in the mock world")
    p.add_argument("--checkpoint", required=True, help="run folder or name under runs/")
    p.add_argument("--task", default=None, choices=["pickplace", "stack"],
                   help="mock world task (default: the one the policy was trained on; "
                        "pickplace for checkpoints that do not say)")
    p.add_argument("--rollouts", type=int, default=20, help="how many rollouts")
    p.add_argument("--seed", type=int, default=1000, help="seed of the first rollout")
    p.add_argument(
        "--actions",
        default="auto",
        choices=["auto", "joint", "pose"],
        help="command the TCP poses through IK (pose; auto is pose: right whatever the base's "
        "pose) or the joint actions (joint: right only for the recordings' base pose)",
    )
    p.add_argument("--ensemble-m", type=float, default=0.01, help="ensembling weight exp(-m i)")
    p.add_argument("--threads", type=positive_int, default=1,
                   help="torch CPU threads for inference")
    p.add_argument("--max-time", type=float, default=40.0, help="seconds per rollout")
    add_common(p)
    p.set_defaults(func=run)
