"""The sessions layer's exception hierarchy; every message names what was wrong and where."""

from __future__ import annotations

import errno


class SessionsError(Exception):
    """Base class of every error raised by ``sessions``."""


class EpisodeNotFoundError(SessionsError, LookupError):
    """No episode matches an id (or id prefix); the message lists close matches."""


class AmbiguousEpisodeError(SessionsError, ValueError):
    """An id prefix matches several episodes."""


class InvalidValueError(SessionsError, ValueError):
    """A label, modality, tag or other value is not one of the valid choices."""


class EpisodeFileError(SessionsError):
    """An episode file is corrupt, foreign or unreadable; ``path`` names it."""

    def __init__(self, path: object, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path = path
        self.reason = reason


class RecordingError(SessionsError):
    """The recorder stopped (write error, full disk); what was written before is kept."""


class CalibrationMissingError(SessionsError):
    """A step needs a calibration that is not stored (or not usable); the message names the
    ``armimic calibrate`` command to run."""


class RecordingRefusedError(CalibrationMissingError, RecordingError):
    """A ``robot`` recording would have no depth collision check (no camera calibration); the
    message names the command to run, or ``--no-environment``. Nothing was recorded."""


class DiskFullError(RecordingError):
    """The disk holding an episode is full (or below the configured minimum before it starts).

    file: the episode file; samples_kept: grid samples safely on disk (0 when refused at the
    start); free_bytes: free space on the file's filesystem when it was detected [bytes].
    """

    def __init__(self, file: object, samples_kept: int, free_bytes: int, detail: str = "") -> None:
        self.file = file
        self.samples_kept = samples_kept
        self.free_bytes = free_bytes
        free = f"{free_bytes / 2**20:.1f} MB free"
        super().__init__(
            f"disk full: {detail}" if detail else
            f"disk full: recording {file} stopped; its {samples_kept} samples written before "
            f"are kept ({free}; free some space before recording again)"
        )  # fmt: skip


class AlignmentError(SessionsError, ValueError):
    """An episode cannot be aligned (no samples, missing required stream)."""


class ReplayError(SessionsError, ValueError):
    """An episode cannot be replayed (no joint trajectory, unknown robot backend)."""


def is_disk_full(exc: BaseException) -> bool:
    """True for the OSError of a full disk (or an exhausted quota)."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)
