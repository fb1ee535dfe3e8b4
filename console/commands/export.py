"""`armimic export lerobot`: a processed dataset, or recorded episodes processed on the fly as
`armimic process` does, written as a LeRobotDataset v3.0 folder (docs/lerobot.md)."""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

from console.cli import add_common, emit, fail
from console.cli_common import resolve
from console.commands.process import parse_hw
from sessions.errors import SessionsError
from sessions.paths import data_dir, datasets_dir

if TYPE_CHECKING:  # pyarrow and av load only when exporting, not with every armimic command
    from learning.export.lerobot import ExportSummary

#: A Hub repository name, ``owner/name`` (what lerobot-train's --dataset.repo_id takes).
REPO_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[A-Za-z0-9][\w.-]*$")


def progress(args: argparse.Namespace, verb: str) -> Callable[[int, int, str], None]:
    """A per-episode progress line on stderr (JSON with --json)."""

    def tick(k: int, n: int, eid: str) -> None:
        msg = {verb: k, "total": n, "episode": eid}
        print(json.dumps(msg) if args.json else f"{verb} {k}/{n} {eid}", file=sys.stderr)

    return tick


def train_command(summary: ExportSummary) -> str:
    """LeRobot 0.4's command line that trains its ACT on the export (docs/lerobot.md)."""
    return (
        f"lerobot-train --dataset.repo_id={summary.repo_id} --dataset.root={summary.out} "
        f"--policy.type=act --policy.push_to_hub=false --output_dir=outputs/train/act_"
        f"{summary.out.name}"
    )


def known_datasets(root: Path) -> str:
    names = sorted(p.parent.name for p in datasets_dir(root).glob("*/manifest.json"))
    return f"datasets here: {', '.join(names)}" if names else "none yet (`armimic process`)"


def export_from_episodes(args: argparse.Namespace, root: Path, out: Path,
                         repo_id: str) -> ExportSummary | str:  # fmt: skip
    """Process the episodes ``args.episodes`` selects into a temporary dataset beside ``out``,
    then export it; returns the summary, or an error message."""
    from learning.export.lerobot import export_lerobot
    from learning.processing.build import DEFAULT_HW, build_dataset, select_episodes
    from sessions.store import EpisodeStore

    with EpisodeStore(root) as store:
        try:
            selected = select_episodes(store, args.episodes)
        except (SessionsError, ValueError) as exc:
            return f"--episodes {args.episodes!r}: {exc}"
        records = [r for r in selected if r.frames > 0]
        if not records:
            return f"--episodes {args.episodes!r}: no complete episode with samples matches"
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=f".{out.name}.processed-", dir=out.parent) as tmp:
            dataset = Path(tmp) / "dataset"
            build_dataset(store, records, dataset, args.size or DEFAULT_HW,
                          on_episode=progress(args, "processed"),
                          pose_frame=args.pose_frame)  # fmt: skip
            return export_lerobot(dataset, out, repo_id, args.codec, args.robot_line, args.force,
                                  progress(args, "exported"))  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from learning.export.lerobot import check_out, export_lerobot

    root = data_dir(args.data_dir)
    out = Path(args.out).expanduser().resolve()
    repo_id = args.repo_id or f"armimic/{out.name}"
    if not REPO_ID.match(repo_id):
        return fail(args, f"--repo-id {repo_id!r}: must be a Hub name owner/name")
    dataset = resolve(args.dataset, datasets_dir(root)) if args.dataset else None
    if dataset is not None and not (dataset / "manifest.json").is_file():
        return fail(args, f"--dataset {args.dataset!r}: no dataset at {dataset}; "
                          f"{known_datasets(root)}")  # fmt: skip
    check_out(out, args.force)  # before any processing
    if dataset is not None:
        result: ExportSummary | str = export_lerobot(
            dataset, out, repo_id, args.codec, args.robot_line, args.force,
            progress(args, "exported"),
        )  # fmt: skip
    else:
        result = export_from_episodes(args, root, out, repo_id)
    if isinstance(result, str):
        return fail(args, result)
    payload = {**asdict(result), "train_command": train_command(result)}
    emit(args, payload, f"LeRobot dataset {result.out}: {result.episodes} episodes, "
                        f"{result.frames} frames at {result.fps} Hz, videos {result.codec}\n"
                        f"train: {payload['train_command']}")  # fmt: skip
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="write datasets in other tools' formats")
    formats = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    lr = formats.add_parser(
        "lerobot", help="a LeRobotDataset v3.0 folder (parquet + mp4) for LeRobot's policies"
    )
    source = lr.add_mutually_exclusive_group(required=True)
    source.add_argument("--dataset", help="processed dataset folder or name under datasets/")
    source.add_argument(
        "--episodes",
        help="task=...,modality=...,label=... or episode ids: processed on the fly as "
        "`armimic process` does",
    )
    lr.add_argument("--out", required=True, help="folder to write (must not exist or be empty)")
    lr.add_argument(
        "--repo-id", default=None, help="Hub name owner/name (default: armimic/<out folder name>)"
    )
    lr.add_argument(
        "--codec",
        choices=("libx264", "libsvtav1"),
        default="libx264",
        help="video encoder (H.264 or AV1, yuv420p); default %(default)s",
    )
    lr.add_argument(
        "--robot-line",
        action="store_true",
        help="images with the red line along the virtual robot (as deployment draws it) where "
        "an episode stores that variant",
    )
    lr.add_argument("--force", action="store_true", help="replace an earlier export at --out")
    lr.add_argument(
        "--size",
        type=parse_hw,
        default=None,
        help="with --episodes: stored image size HxW (default: as `armimic process`, 120x160)",
    )
    lr.add_argument(
        "--pose-frame",
        choices=("camera", "base"),
        default="camera",
        help="with --episodes: frame of the TCP poses (see `armimic process`)",
    )
    add_common(lr)
    lr.set_defaults(func=run)
