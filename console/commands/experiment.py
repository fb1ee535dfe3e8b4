"""`armimic experiment`: the paper's table on the mock world, resumable (learning.experiment)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from console.cli import add_common, fail, positive_int
from console.cli_common import guarded
from sessions.paths import data_dir


@guarded
def cmd_experiment(args: argparse.Namespace) -> int:
    from learning.act import preset
    from learning.experiment import DATA_KINDS, CellResult, ExperimentSpec, run_experiment, table
    from learning.train import pick_device

    work = Path(args.work) if args.work else data_dir(args.data_dir) / "experiments"
    try:
        spec = ExperimentSpec(task=args.task, demos=args.demos, seed=args.seed,
                              rollouts=args.rollouts, work=work, steps=args.steps,
                              data=(args.data,) if args.data else DATA_KINDS,
                              views=tuple(v.strip() for v in args.views.split(",")),
                              view_rotation=args.view_rotation, device=args.device)  # fmt: skip
        if args.view_rotation is not None:
            preset("cpu").replace(view_rotation_deg=args.view_rotation)  # checks the range
        pick_device(args.device)  # before hours of recording, not after
    except (ValueError, RuntimeError) as exc:
        return fail(args, str(exc))
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)

    def say(line: str) -> None:
        print(json.dumps({"progress": line}) if args.json else line, file=sys.stderr, flush=True)

    def cell(r: CellResult) -> None:
        if args.json:
            print(json.dumps(r.to_dict()), flush=True)

    results = run_experiment(spec, say, cell)
    if not args.json:
        print(table(results))
        print(
            f"{spec.rollouts} rollouts per cell on seeds {spec.eval_seed}.."
            f"{spec.eval_seed + spec.rollouts - 1} (never recorded); work folder {work}"
        )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="record, process, train and evaluate the paper's comparison on the mock world "
        "(resumable: finished stages are kept)",
    )
    p.add_argument("--task", default="pickplace", help="mock task: pickplace | stack")
    p.add_argument("--demos", type=positive_int, required=True, help="demos N per source")
    p.add_argument("--seed", type=int, default=0, help="experiment seed (picks world seeds)")
    p.add_argument("--rollouts", type=positive_int, default=40, help="evaluation rollouts R")
    p.add_argument(
        "--data",
        choices=("robot", "teleop", "mixed", "hand"),
        default=None,
        help="one cell (default: all four)",
    )
    p.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="training steps (default: the cpu preset's)",
    )
    p.add_argument(
        "--views",
        default="ext",
        help="image streams the policies see: ext, or ego,ext (default: ext)",
    )
    p.add_argument(
        "--view-rotation",
        type=float,
        default=None,
        metavar="DEG",
        help="training augmentation (default: the cpu preset's; docs/learning.md)",
    )
    p.add_argument("--device", default="auto", help="training device: auto | cuda | mps | cpu")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    p.add_argument(
        "--work",
        default=None,
        help="work folder (default: DATA_DIR/experiments); rerun to continue",
    )
    add_common(p)
    p.set_defaults(func=cmd_experiment)
