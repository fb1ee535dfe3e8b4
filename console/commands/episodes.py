"""`armimic episodes list|show|open|label|note|tag|delete|restore|purge|rebuild-index`: the
episode index of the data folder (see docs/recording.md; `open`: docs/foxglove.md)."""

from __future__ import annotations

import argparse
import getpass
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from console.cli import add_common, emit
from console.cli_common import guarded, open_store, report_problems
from console.episode_rows import rate_text
from sessions.episode import LABELS, MODALITIES
from sessions.store import EpisodeRecord, EpisodeStore


def _when(ns: int) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(ns / 1e9)) if ns else "-"


def row_line(r: EpisodeRecord) -> str:
    tags = ",".join(r.tags)
    return (
        f"{r.id:34} {r.task:9} {r.modality:7} {_when(r.start_wall_ns)} {r.duration_s:6.1f}s "
        f"{r.frames:5d} fr {rate_text(r):>7} {len(r.pauses):2d} pauses {r.label:10} "
        f"{r.status:9} {tags}"
    )


def show_text(r: EpisodeRecord) -> str:
    lines = [f"{k:18} {rate_text(r) if k == 'achieved_rate_hz' else v}"
             for k, v in r.to_dict().items() if k not in ("pauses", "tags")]  # fmt: skip
    lines.append(f"{'tags':18} {', '.join(r.tags) or '-'}")
    lines.append(f"{'pauses':18} {len(r.pauses)}")
    lines += [f"  {a:7.2f}s – {b:7.2f}s  {reason}" for a, b, reason in r.pauses]
    return "\n".join(lines)


@guarded
def cmd_list(args: argparse.Namespace) -> int:
    with open_store(args) as store:
        rows = store.episodes(task=args.task, modality=args.modality, label=args.label,
                          trashed=args.trash)  # fmt: skip
        text = "\n".join(row_line(r) for r in rows) or "(no episodes)"
        emit(args, {"episodes": [r.to_dict() for r in rows],
                    "problems": [p.__dict__ for p in store.problems]}, text)  # fmt: skip
    return 0


def _one(fn: Callable[[EpisodeStore, argparse.Namespace], EpisodeRecord], verb: str) -> Any:
    @guarded
    def run(args: argparse.Namespace) -> int:
        with open_store(args) as store:
            r = fn(store, args)
            emit(args, r.to_dict(), f"{verb} {r.id}" if verb else show_text(r))
        return 0

    return run


FOXGLOVE_APP = "https://app.foxglove.dev"
#: The Foxglove layout of docs/foxglove.md (present in a source checkout).
LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"


def view_instructions(path: Path) -> dict[str, Any]:
    """How to look at an episode file in Foxglove from the machine the operator sits at."""
    remote = f"{getpass.getuser()}@{socket.gethostname()}:{path}"
    return {
        "app": FOXGLOVE_APP,
        "copy": f"scp {remote} .",
        "desktop": f"foxglove-studio {path.name}",
        "layout": str(LAYOUT) if LAYOUT.exists() else None,
        "steps": [f"copy the file to your machine: scp {remote} .",
                  f"open {FOXGLOVE_APP} (or the Foxglove desktop app), choose "
                  f"'Open local file(s)...' and pick {path.name}",
                  "import the layout docs/foxglove-layout.json (Layout menu > Import from file)"],
    }  # fmt: skip


@guarded
def cmd_open(args: argparse.Namespace) -> int:
    with open_store(args) as store:
        r = store.get(args.id)
        path = store.file_path(r).resolve()
        view = view_instructions(path)
        size = path.stat().st_size if path.exists() else None
        text = "\n".join([str(path), *(f"  {i}. {s}" for i, s in enumerate(view["steps"], 1))])
        emit(args, {"id": r.id, "path": str(path), "size_bytes": size, "view": view}, text)
    return 0


@guarded
def cmd_many(args: argparse.Namespace) -> int:
    with open_store(args) as store:
        fn = store.delete if args.action == "delete" else store.restore
        done = [fn(i) for i in args.ids]
        verb = "moved to trash" if args.action == "delete" else "restored"
        emit(args, {"episodes": [r.to_dict() for r in done]},
             "\n".join(f"{verb}: {r.id}" for r in done))  # fmt: skip
    return 0


@guarded
def cmd_purge(args: argparse.Namespace) -> int:
    with open_store(args) as store:
        targets = args.ids or [r.id for r in store.episodes(trashed=True)]
        if not args.yes:
            print(f"armimic episodes purge: would delete {len(targets)} trashed episode(s) for "
                  "good; add --yes to do it", file=sys.stderr)  # fmt: skip
            return 2
        gone = store.purge(args.ids or None)
        emit(args, {"purged": gone}, f"purged {len(gone)} episode(s)")
    return 0


@guarded
def cmd_rebuild(args: argparse.Namespace) -> int:
    store = EpisodeStore(args.data_dir, recover=False)
    with store:
        rep = store.rebuild_index()
        report_problems(rep.problems)
        payload = {"indexed": rep.added, "recovered": rep.recovered,
                   "problems": [p.__dict__ for p in rep.problems]}  # fmt: skip
        emit(
            args,
            payload,
            f"indexed {len(rep.added)} episode(s), recovered "
            f"{len(rep.recovered)}, skipped {len(rep.problems)} file(s)",
        )
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("episodes", help="list, label, tag, delete and restore episodes")
    sub = p.add_subparsers(dest="episodes_command", metavar="ACTION", required=True)

    ls = sub.add_parser("list", help="list episodes")
    ls.add_argument("--task", help="only episodes of this task")
    ls.add_argument("--modality", choices=MODALITIES, help="only episodes of this modality")
    ls.add_argument("--label", choices=LABELS, help="only episodes with this label")
    ls.add_argument("--trash", action="store_true", help="list the trash instead")
    ls.set_defaults(func=cmd_list)

    def one(
        name: str, help_: str, fn: Any, verb: str, extra: Callable[[Any], object] | None = None
    ) -> None:
        sp = sub.add_parser(name, help=help_)
        sp.add_argument("id", help="episode id, or a unique prefix or suffix of it")
        if extra:
            extra(sp)
        add_common(sp, data="read")
        sp.set_defaults(func=_one(fn, verb))

    one("show", "show one episode", lambda s, a: s.get(a.id), "")
    op = sub.add_parser("open", help="print an episode's file and how to view it in Foxglove")
    op.add_argument("id", help="episode id, or a unique prefix or suffix of it")
    add_common(op, data="read")
    op.set_defaults(func=cmd_open)
    one(
        "label",
        "label an episode",
        lambda s, a: s.label(a.id, a.label),
        "labelled",
        lambda sp: sp.add_argument("label", help=f"one of {', '.join(LABELS)}"),
    )
    one(
        "note",
        "set (or --append to) an episode's notes",
        lambda s, a: s.note(a.id, a.text, append=a.append),
        "noted",
        lambda sp: (sp.add_argument("text"), sp.add_argument("--append", action="store_true",
                                                       help="add to the notes")),
    )
    one(
        "tag",
        "add/remove tags",
        lambda s, a: s.tag(a.id, tuple(a.add), tuple(a.remove)),
        "tagged",
        lambda sp: (
            sp.add_argument("--add", nargs="+", default=[], help="tags to add"),
            sp.add_argument("--remove", nargs="+", default=[], help="tags to remove"),
        ),
    )
    for action, help_ in (
        ("delete", "move episodes to the trash"),
        ("restore", "bring episodes back from the trash"),
    ):
        sp = sub.add_parser(action, help=help_)
        sp.add_argument("ids", nargs="+", metavar="ID")
        add_common(sp, data="read")
        sp.set_defaults(func=cmd_many, action=action)
    pg = sub.add_parser("purge", help="delete trashed episodes for good")
    pg.add_argument("ids", nargs="*", metavar="ID", help="default: the whole trash")
    pg.add_argument("--yes", action="store_true", help="really delete")
    add_common(pg, data="read")
    pg.set_defaults(func=cmd_purge)
    rb = sub.add_parser("rebuild-index", help="rebuild the index from the episode files")
    add_common(rb, data="read")
    rb.set_defaults(func=cmd_rebuild)
    add_common(ls, data="read")
