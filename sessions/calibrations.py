"""Stored calibrations: versioned JSON files under ``<data>/calibration/``.

One file per calibration, never overwritten: ``<kind>__<camera>__v<NNNN>.json``; the newest
version of a kind and camera is the current one. Kinds (frames as in core.board / core.frames):

- ``track_cam``: the external camera's optical frame in the headset's tracking frame, T_track_cam
  (``armimic calibrate camera``, methods ``board`` / ``touch``).
- ``base_cam``: the camera in the robot base frame, T_base_cam, for deployment
  (``armimic calibrate robot``, methods ``touch`` / ``handeye``).
- ``cam_base``: the robot base placement for collection in the camera frame, T_cam_base
  (method ``joystick``: placed by eye, no residual). It replaces the per-collection-set
  T_track_base files of ``sessions.base_calibration`` (``<set>.json`` in the same folder, which
  this module never lists; ``sessions.anchor.migrate_track_base`` converts them).

A calibration whose RMS residual exceeds ``MAX_RESIDUAL_MM`` of its kind is refused before
anything is written.
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import re
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from core.board import BoardSpec
from core.poses import FloatArray, as_pose
from core.rigid_fit import CalibrationError
from sessions.base_calibration import load_base
from sessions.errors import InvalidValueError

log = logging.getLogger(__name__)

KINDS = ("track_cam", "base_cam", "cam_base")
METHODS = ("board", "touch", "handeye", "joystick")
#: Largest RMS residual [mm] a calibration of a kind may have to be stored (and pass doctor):
#: the headset's hand tracking is good to a few mm, a robot's TCP to well under one.
MAX_RESIDUAL_MM: Mapping[str, float] = {"track_cam": 15.0, "base_cam": 5.0}
#: A calibration older than this [days] is flagged: cameras get nudged, tables get moved.
MAX_AGE_DAYS = 30.0
#: The file format written; files of a newer format are skipped with a warning.
FORMAT = 1

_CAMERA = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_FILE = re.compile(r"^(track_cam|base_cam|cam_base)__(.+)__v(\d{4,})\.json$")


@dataclass(frozen=True)
class CalibrationFile:
    """One stored calibration.

    kind: one of KINDS; T: the transform the kind names (4x4 [m]); method: one of METHODS;
    camera: the external camera's name; residual_mm: RMS residual [mm] (None where none is
    measured, e.g. ``joystick``); residuals_mm: per point [mm]; points: points or poses used;
    created: when it was measured [Unix s]; devices: serials by role ("headset", "camera",
    "robot") where known; board: the board used, if any; version: 1, 2, ... per kind and camera
    (0 until saved); path: the file (None until saved).
    """

    kind: str
    T: FloatArray
    method: str
    camera: str = "camera"
    residual_mm: float | None = None
    residuals_mm: tuple[float, ...] = ()
    points: int = 0
    created: float = field(default_factory=time.time)
    devices: Mapping[str, str] = field(default_factory=dict)
    board: BoardSpec | None = None
    version: int = 0
    path: Path | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise CalibrationError(f"calibration kind {self.kind!r}: use one of {list(KINDS)}")
        if self.method not in METHODS:
            raise CalibrationError(f"calibration method {self.method!r}: use one of "
                                   f"{list(METHODS)}")  # fmt: skip
        if not _CAMERA.match(self.camera):
            raise CalibrationError(f"camera name {self.camera!r}: use 1-64 letters, digits, "
                                   "'_', '-' or '.'")  # fmt: skip
        try:
            as_pose(self.T, f"{self.kind} T")
        except ValueError as exc:
            raise CalibrationError(str(exc)) from exc

    @property
    def created_iso(self) -> str:
        return datetime.datetime.fromtimestamp(self.created, datetime.UTC).isoformat()

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "kind": self.kind, "camera": self.camera, "method": self.method,
            "version": self.version, "T": np.asarray(self.T, np.float64).round(12).tolist(),
            "residual_mm": self.residual_mm, "residuals_mm": list(self.residuals_mm),
            "points": self.points, "created": self.created, "created_iso": self.created_iso,
            "devices": dict(self.devices),
            "board": None if self.board is None else asdict(self.board),
        }  # fmt: skip

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], path: Path | None = None) -> CalibrationFile:
        board = d.get("board")
        residual = d.get("residual_mm")
        return cls(
            kind=str(d["kind"]), T=np.asarray(d["T"], dtype=np.float64), method=str(d["method"]),
            camera=str(d["camera"]), residual_mm=None if residual is None else float(residual),
            residuals_mm=tuple(float(r) for r in d.get("residuals_mm", ())),
            points=int(d.get("points", 0)), created=float(d["created"]),
            devices={str(k): str(v) for k, v in dict(d.get("devices", {})).items()},
            board=None if board is None else BoardSpec(**board), version=int(d["version"]),
            path=path,
        )  # fmt: skip


def folder(root: Path) -> Path:
    return Path(root) / "calibration"


def refusal(cal: CalibrationFile) -> str | None:
    """Why ``cal`` must not be stored (residual above its kind's MAX_RESIDUAL_MM), else None."""
    limit = MAX_RESIDUAL_MM.get(cal.kind)
    if limit is None or cal.residual_mm is None:
        return None
    if not cal.residual_mm <= limit:  # NaN is refused too
        return (f"{cal.kind} residual {cal.residual_mm:.1f} mm is above the {limit:.0f} mm limit: "
                "nothing stored; check that the board has not moved and the points were touched "
                "in the order shown, then run the calibration again")  # fmt: skip
    return None


def save_calibration(root: Path, cal: CalibrationFile) -> Path:
    """Write ``cal`` as the next version of its kind and camera and return the file.

    Raises CalibrationError (nothing written) when its residual is above the threshold."""
    why = refusal(cal)
    if why is not None:
        raise CalibrationError(why)
    out = folder(root)
    out.mkdir(parents=True, exist_ok=True)
    same = _of(list_calibrations(root), cal.kind, cal.camera)
    version = max((c.version for c in same), default=0)
    while True:
        version += 1
        path = out / f"{cal.kind}__{cal.camera}__v{version:04d}.json"
        tmp = out / f".{path.name}.{os.getpid()}.tmp"
        tmp.write_text(json.dumps(replace(cal, version=version).to_dict(), indent=1))
        try:
            os.link(tmp, path)  # fails if the version exists: a file is never overwritten
        except FileExistsError:
            continue
        finally:
            tmp.unlink()
        return path


def list_calibrations(root: Path) -> list[CalibrationFile]:
    """Every stored calibration, oldest first (unreadable files are skipped with a warning)."""
    found = []
    directory = folder(root)
    paths = sorted(directory.iterdir()) if directory.is_dir() else []
    for path in paths:
        if not _FILE.match(path.name):
            continue
        try:
            data = json.loads(path.read_text())
            if int(data.get("format", 0)) > FORMAT:
                raise ValueError(f"format {data['format']} is newer than this armimic ({FORMAT})")
            found.append(CalibrationFile.from_dict(data, path))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("%s: not a calibration file (%s); skipped", path, exc)
    return sorted(found, key=lambda c: (c.created, c.version))


def current(root: Path, kind: str, camera: str = "camera") -> CalibrationFile | None:
    """The newest calibration of ``kind`` for ``camera``, None when there is none."""
    cals = _of(list_calibrations(root), kind, camera)
    return max(cals, key=lambda c: c.version) if cals else None


def check(cal: CalibrationFile, now_unix_s: float | None = None) -> list[str]:
    """What is wrong with a stored calibration (residual above threshold, too old); empty if
    nothing is."""
    problems = []
    why = refusal(cal)
    if why is not None:
        problems.append(why.split(":")[0])
    age_days = ((time.time() if now_unix_s is None else now_unix_s) - cal.created) / 86400.0
    if age_days > MAX_AGE_DAYS:
        problems.append(f"{cal.kind} calibration is {age_days:.0f} days old (max "
                        f"{MAX_AGE_DAYS:.0f}): cameras get nudged, run it again")  # fmt: skip
    return problems


def legacy_base_sets(root: Path) -> list[str]:
    """Collection sets that still have an old-format T_track_base file
    (``sessions.base_calibration``), to be migrated to ``cam_base`` at their next session."""
    directory = folder(root)
    names = sorted(p.stem for p in directory.glob("*.json")) if directory.is_dir() else []
    sets = []
    for name in names:
        if _FILE.match(f"{name}.json"):
            continue
        try:
            if load_base(root, name) is not None:
                sets.append(name)
        except InvalidValueError as exc:
            log.warning("%s; skipped", exc)
    return sets


def _of(cals: list[CalibrationFile], kind: str, camera: str) -> list[CalibrationFile]:
    return [c for c in cals if c.kind == kind and c.camera == camera]
