"""`armimic process`: turn recorded episodes into a training dataset (see docs/learning.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from console.cli import add_common, emit, fail, positive_int
from console.cli_common import resolve
from sessions.errors import SessionsError
from sessions.paths import data_dir, datasets_dir


def parse_hw(text: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be HxW, e.g. 120x160, got {text!r}") from None
    return h, w


def run(args: argparse.Namespace) -> int:
    from learning.processing.build import build_dataset, select_episodes
    from sessions.store import EpisodeStore

    root = data_dir(args.data_dir)
    out = resolve(args.out, datasets_dir(root))
    with EpisodeStore(root) as store:
        try:
            selected = select_episodes(store, args.episodes)
        except (SessionsError, ValueError) as exc:
            return fail(args, f"--episodes {args.episodes!r}: {exc}")
        # an episode killed before its first chunk reached the disk is recovered with 0 samples
        records = [r for r in selected if r.frames > 0]
        empty = [r.id for r in selected if r.frames == 0]
        if empty:
            note = {"skipped": empty, "reason": "no samples (recovered empty)"}
            print(json.dumps(note) if args.json else f"note: skipping {len(empty)} episode(s) "
                  f"without samples: {', '.join(empty)}", file=sys.stderr)  # fmt: skip

        def tick(k: int, n: int, eid: str) -> None:
            msg = {"processed": k, "total": n, "episode": eid}
            print(json.dumps(msg) if args.json else f"processed {k}/{n} {eid}", file=sys.stderr)

        summary = build_dataset(
            store,
            records,
            out,
            args.size,
            Path(args.preview) if args.preview else None,
            on_episode=tick,
            pose_frame=args.pose_frame,
            workers=args.workers,
            views=args.views,
        )
    emit(
        args,
        summary,
        f"dataset {summary['dataset']}: {summary['episodes']} episodes "
        f"({', '.join(f'{n} {m}' for m, n in summary['modalities'].items())}), "
        f"{summary['steps']} steps at {summary['rate_hz']} Hz, views "
        f"{','.join(summary['views'])}, poses in the "
        f"{summary['pose_frame']} frame; {summary['episodes_per_s']:.2f} episodes/s with "
        f"{summary['workers']} worker(s)",
    )
    return 0


def parse_views(text: str) -> list[str]:
    views = [v.strip() for v in text.split(",")]
    if not all(views) or len(set(views)) != len(views):
        raise argparse.ArgumentTypeError(f"views must be distinct names joined by commas, e.g. "
                                         f"ext,ego; got {text!r}")  # fmt: skip
    return views


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("process", help="mask, red-line and pair recorded episodes into a dataset")
    p.add_argument(
        "--episodes",
        default=None,
        help="task=...,modality=...,label=... or episode ids (default: all complete)",
    )
    p.add_argument("--out", required=True, help="dataset folder or name under datasets/")
    p.add_argument("--size", type=parse_hw, default=(120, 160), help="stored image size HxW")
    p.add_argument("--preview", default=None, help="folder for PNG previews of masks and lines")
    p.add_argument(
        "--pose-frame",
        choices=("camera", "base"),
        default="camera",
        help="frame of the TCP poses in observations and actions: the external camera's "
        "(default; independent of where the robot base stood) or the robot base's",
    )
    p.add_argument(
        "--views",
        type=parse_views,
        default=None,
        help="image streams to process, in the policy's order, e.g. ext,ego or ext "
        "(default: every one the episodes share)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="processes working on episodes in parallel (default: one per CPU core)",
    )
    add_common(p)
    p.set_defaults(func=run)
