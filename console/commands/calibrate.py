"""`armimic calibrate`: the printable board and the stored calibrations (docs/calibration.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from console.cli import add_common, emit, fail
from core.board import DEFAULT_BOARD, board_texture
from sessions import calibrations
from sessions.paths import data_dir

#: Default print resolution of the board PNG: 300 dpi [px/m].
PRINT_PX_PER_M = 300 / 0.0254


def cmd_board(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        return fail(args, f"--out {out}: write a .png file (printed at {args.dpi:.0f} dpi)")
    px_per_m = args.dpi / 0.0254
    w_m, h_m = DEFAULT_BOARD.size_m
    if not cv2.imwrite(str(out), board_texture(DEFAULT_BOARD, px_per_m)):
        return fail(args, f"could not write {out}")
    square_mm = DEFAULT_BOARD.square_m * 1000
    emit(args, {"file": str(out), "px_per_m": px_per_m, "dpi": args.dpi,
                "sheet_mm": [round(w_m * 1000, 1), round(h_m * 1000, 1)],
                "square_mm": square_mm},
         f"wrote {out}: print at {args.dpi:.0f} dpi, 100 % scale ({px_per_m:.1f} px/m); the sheet "
         f"is {w_m * 1000:.0f} x {h_m * 1000:.0f} mm, each square must measure "
         f"{square_mm:.1f} mm")  # fmt: skip
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    root = data_dir(args.data_dir)
    cals = calibrations.list_calibrations(root)
    rows = [{"kind": c.kind, "camera": c.camera, "method": c.method, "version": c.version,
             "residual_mm": c.residual_mm, "points": c.points, "created": c.created_iso,
             "file": str(c.path), "problems": calibrations.check(c)} for c in cals]  # fmt: skip
    legacy = calibrations.legacy_base_sets(root)
    lines = [f"{c.kind:9} {c.camera:10} v{c.version:<3} {c.method:8} "
             + ("-" if c.residual_mm is None else f"{c.residual_mm:.1f} mm")
             + f"  {c.created_iso}  {'; '.join(calibrations.check(c))}" for c in cals]  # fmt: skip
    lines += [f"old base placement of set {s!r}: migrated at its next session" for s in legacy]
    emit(args, {"calibrations": rows, "old_base_sets": legacy},
         "\n".join(lines) or f"no calibrations in {calibrations.folder(root)}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("calibrate", help="calibration board and stored calibrations")
    sub = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    board = sub.add_parser("board", help="write the printable calibration board (PNG)")
    board.add_argument("--out", required=True, help="PNG file to write")
    board.add_argument("--dpi", type=float, default=300.0, help="print resolution (default 300)")
    add_common(board)
    board.set_defaults(func=cmd_board)
    lst = sub.add_parser("list", help="the stored calibrations, newest last")
    add_common(lst)
    lst.set_defaults(func=cmd_list)
