"""Named points between the steps of a multi-step change to episode files and the index.

Every such change (recover, edit, delete, restore, purge, rebuild-index) is ordered so that a crash
at any of these points leaves a state the next ``EpisodeStore`` open completes or undoes. The
reliability tests prove it by raising (or SIGKILLing the process) from ``HOOK`` at each point.
"""

from __future__ import annotations

from collections.abc import Callable

HOOK: Callable[[str], None] | None = None


def reached(name: str) -> None:
    """Mark that the step before ``name`` is done (durably) and the next has not begun."""
    if HOOK is not None:
        HOOK(name)
