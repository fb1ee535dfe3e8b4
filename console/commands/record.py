"""`armimic record`: record episodes headless (mock world by default; see docs/recording.md)."""

from __future__ import annotations

import argparse
import json

from console.cli import add_common, emit
from console.cli_common import guarded
from sessions.collect import CollectResult, record_episodes
from sessions.episode import MODALITIES
from sessions.errors import RecordingError


@guarded
def cmd_record(args: argparse.Namespace) -> int:
    def progress(i: int, r: CollectResult) -> None:
        rec = r.record
        line = {"episode": i + 1, "of": args.episodes, "id": rec.id, "frames": rec.frames,
                "pauses": len(rec.pauses), "drops": rec.drops, "status": rec.status,
                "human_success": r.human_success, "wall_s": round(r.wall_s, 2)}  # fmt: skip
        if args.json:
            print(json.dumps(line), flush=True)
        else:
            print(f"episode {i + 1}/{args.episodes} {rec.id}: {rec.frames} frames, "
                  f"{rec.duration_s:.1f} s, {len(rec.pauses)} pauses, {rec.drops} drops, "
                  f"{rec.status}, demo success {r.human_success}, {r.wall_s:.1f} s wall",
                  flush=True)  # fmt: skip

    try:
        results = record_episodes(
            args.task, args.episodes, hal_config=args.hal, realtime=args.realtime,
            modality=args.modality, seed=args.seed, data_dir=args.data_dir,
            operator=args.operator, images=not args.no_ego, progress=progress,
            no_environment=args.no_environment,
        )  # fmt: skip
    except RecordingError as exc:  # a full disk: one JSON error under --json (else `guarded`)
        if not args.json:
            raise
        print(json.dumps({"error": str(exc)}), flush=True)
        return 2
    ok = sum(r.record.status == "ok" for r in results)
    emit(args, {"recorded": len(results), "ok": ok, "ids": [r.record.id for r in results]},
         f"recorded {len(results)} episode(s), {ok} ok")  # fmt: skip
    return 0 if ok == len(results) else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("record", help="record episodes headless (mock world by default)")
    p.add_argument("--task", default="pickplace", help="task name (mock: pickplace | stack)")
    p.add_argument("--episodes", type=int, default=1, help="how many episodes to record")
    p.add_argument("--hal", default=None, metavar="CONFIG", help="HAL TOML (default: mock world)")
    p.add_argument("--realtime", action="store_true", help="run at wall-clock speed")
    p.add_argument("--modality", choices=MODALITIES[:3], default="robot",
                   help="robot: the virtual arm follows the hand; hand: the hand only; teleop: "
                   "the hand drives the real (or mock) arm through the safety gate, its "
                   "measured joints recorded")
    p.add_argument("--seed", type=int, default=0, help="world seed of the first episode")
    p.add_argument("--operator", default="", help="operator name stored with each episode")
    p.add_argument(
        "--no-ego",
        action="store_true",
        help="skip egocentric images (the mock renders them slowly)",
    )
    p.add_argument(
        "--no-environment",
        action="store_true",
        help="record without the depth collision check (no camera calibration; stored in each "
        "episode). Without it a robot session with no calibration refuses to record",
    )
    add_common(p)
    p.set_defaults(func=cmd_record)
