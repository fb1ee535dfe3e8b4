"""Where data lives: one folder for recordings, the index, datasets and training runs."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import platformdirs

ENV_VAR = "ARMIMIC_DATA_DIR"


def data_dir(override: str | os.PathLike[str] | None = None, create: bool = True) -> Path:
    """The data folder: ``override``, else $ARMIMIC_DATA_DIR, else the per-user data dir."""
    raw = override or os.environ.get(ENV_VAR) or platformdirs.user_data_dir("armimic", "armimic")
    path = Path(raw).expanduser().resolve()
    if create:
        path.mkdir(parents=True, exist_ok=True)
        for sub in ("recordings", "trash", "datasets", "runs"):
            (path / sub).mkdir(exist_ok=True)
    return path


def recordings_dir(root: Path) -> Path:
    return root / "recordings"


def trash_dir(root: Path) -> Path:
    return root / "trash"


def datasets_dir(root: Path) -> Path:
    return root / "datasets"


def runs_dir(root: Path) -> Path:
    return root / "runs"


def index_path(root: Path) -> Path:
    return root / "index.sqlite"


def free_bytes(folder: Path) -> int:
    """Free space on the filesystem holding ``folder`` [bytes]."""
    return shutil.disk_usage(folder).free
