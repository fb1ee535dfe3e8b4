"""`armimic train`: train an ACT policy on a processed dataset (see docs/learning.md)."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from console.cli import add_common, emit, fail, positive_int
from console.cli_common import resolve
from sessions.paths import data_dir, datasets_dir, runs_dir

if TYPE_CHECKING:
    from learning.train import TrainProgress


def progress_line(p: TrainProgress) -> str:
    """The human progress line (format documented in docs/learning.md)."""
    return (
        f"step {p.step}/{p.total_steps} loss {p.loss:.4f} l1 {p.l1:.4f} kl {p.kl:.4f} "
        f"lr {p.lr:.2e} it/s {p.it_s:.2f} data {100 * p.data_wait:.0f}% eta {int(p.eta_s)}s"
    )


def without_nproc(argv: list[str]) -> list[str]:
    """``argv`` minus its ``--nproc N`` / ``--nproc=N`` option."""
    out: list[str] = []
    skip = False
    for a in argv:
        if skip:
            skip = False
        elif a == "--nproc":
            skip = True
        elif not a.startswith("--nproc="):
            out.append(a)
    return out


def _relaunch_ddp(args: argparse.Namespace) -> int:
    """Run this same command under torchrun with ``--nproc`` processes (one per GPU)."""
    torchrun = shutil.which("torchrun") or str(Path(sys.executable).with_name("torchrun"))
    cmd = [
        torchrun,
        "--standalone",
        f"--nproc_per_node={args.nproc}",
        "-m",
        "console.cli",
        *without_nproc(sys.argv[1:]),
    ]
    return subprocess.call(cmd, env={**os.environ, "ARMIMIC_DDP_CHILD": "1"})


def run(args: argparse.Namespace) -> int:
    if args.nproc > 1 and not os.environ.get("ARMIMIC_DDP_CHILD"):
        return _relaunch_ddp(args)
    import torch

    from learning.act import preset
    from learning.train import TrainOptions, pick_device, train

    root = data_dir(args.data_dir)
    config = preset(args.preset)
    if args.batch:
        config = config.replace(batch_size=args.batch)
    if args.view_rotation is not None:
        if not 0.0 <= args.view_rotation <= 20.0:
            return fail(args, f"--view-rotation {args.view_rotation}: must be 0-20 degrees")
        config = config.replace(view_rotation_deg=args.view_rotation)
    if args.pretrained:
        config = config.replace(pretrained_backbone=str(Path(args.pretrained).resolve()))
    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        pick_device(args.device)
    except ValueError as exc:
        return fail(args, f"--device {args.device}: {exc}")
    out = resolve(args.out, runs_dir(root))
    from learning.checkpoint import MODEL_FILE, read_config

    if args.resume and args.view_rotation is not None and (out / MODEL_FILE).exists():

        saved = read_config(out).view_rotation_deg
        if saved != args.view_rotation:
            return fail(args, f"--view-rotation {args.view_rotation}: {out} was trained with "
                        f"{saved:g} deg and a resumed run keeps it; drop the option")  # fmt: skip
    opts = TrainOptions(
        dataset=resolve(args.dataset, datasets_dir(root)),
        out=out,
        config=config,
        steps=args.steps,
        resume=args.resume,
        seed=args.seed,
        device=args.device,
        log_every=args.log_every,
        save_every=args.save_every,
        precision=args.precision,
        compile=args.compile,
        cache_mb=args.cache_mb,
        workers=args.workers,
    )

    def show(p: TrainProgress) -> None:
        print(json.dumps(p.to_dict()) if args.json else progress_line(p), flush=True)

    result = train(opts, show)
    if int(os.environ.get("RANK", "0")) == 0:
        mix = ", ".join(f"{n} {m}" for m, n in result.modalities.items())
        emit(args, result.to_dict(), f"trained {result.steps_done} steps on {mix} episodes "
             f"-> {result.run}")  # fmt: skip
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train an ACT policy on a processed dataset")
    p.add_argument("--dataset", required=True, help="dataset folder or name under datasets/")
    p.add_argument("--out", required=True, help="run folder or name under runs/")
    p.add_argument(
        "--preset",
        default="cpu",
        choices=["paper", "cpu"],
        help="model and schedule: the paper's, or small enough for a CPU",
    )
    p.add_argument("--steps", type=int, default=None, help="optimiser steps (default: preset)")
    p.add_argument("--batch", type=int, default=None, help="batch size (default: preset)")
    p.add_argument(
        "--view-rotation",
        type=float,
        default=None,
        metavar="DEG",
        help="augmentation: turn each camera by up to DEG degrees per axis about its optical "
        "centre, poses following (default: preset; 0: off)",
    )
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--nproc", type=int, default=1, help="processes (GPUs) for DDP via torchrun")
    p.add_argument("--device", default="auto", help="auto | cuda | mps | cpu")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--threads", type=positive_int, default=None, help="torch CPU threads")
    p.add_argument(
        "--precision",
        choices=("auto", "fp32", "bf16"),
        default="auto",
        help="bf16 autocast (auto: on CUDA and on CPUs with native bfloat16)",
    )
    p.add_argument("--compile", action="store_true", help="torch.compile the model")
    p.add_argument("--cache-mb", type=int, default=2048, help="memory for decoded frames [MiB]")
    p.add_argument(
        "--workers", type=int, default=None, help="DataLoader workers when frames are not cached"
    )
    p.add_argument(
        "--pretrained",
        default=None,
        help="local torchvision ResNet18 weights (.pth or .safetensors)",
    )
    p.add_argument("--log-every", type=int, default=10, help="progress line every N steps")
    p.add_argument("--save-every", type=int, default=500, help="checkpoint every N steps")
    add_common(p)
    p.set_defaults(func=run)
