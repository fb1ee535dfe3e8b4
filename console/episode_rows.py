"""Episode table rows: what each column shows, filtering and sorting (no textual here)."""

from __future__ import annotations

import bisect
import time
from collections import Counter
from collections.abc import Collection
from typing import Any

from console.models import MOCK_OPERATOR
from sessions.store import EpisodeRecord

#: (key, heading) of the table's columns, in order.
COLUMNS = (
    ("id", "id"),
    ("task", "task"),
    ("modality", "modality"),
    ("operator", "by"),
    ("label", "label"),
    ("start_wall_ns", "date"),
    ("duration_s", "dur s"),
    ("pauses", "pauses"),
    ("infeasible_events", "events"),
)


def short_ids(ids: Collection[str]) -> dict[str, str]:
    """For each id, its shortest tail of whole ``-`` parts that the CLI resolves to it alone
    (``EpisodeStore.get``: no id starts with it, no other id ends with it). Ids are
    ``<start time>-<task>-<random suffix>``: usually the suffix, longer when two share it."""
    ordered = sorted(ids)
    tail_count = Counter(tail for i in set(ids) for tail in _tails(i))

    def is_prefix(tail: str) -> bool:
        k = bisect.bisect_left(ordered, tail)
        return k < len(ordered) and ordered[k].startswith(tail)

    return {i: next((t for t in _tails(i) if tail_count[t] == 1 and not is_prefix(t)), i)
            for i in ids}  # fmt: skip


def _tails(episode_id: str) -> list[str]:
    parts = episode_id.split("-")
    return ["-".join(parts[-n:]) for n in range(1, len(parts))]


def cells(r: EpisodeRecord, short_id: str) -> tuple[str, ...]:
    """The row of ``r``, its id shown as ``short_id`` (from :func:`short_ids`)."""
    date = time.strftime("%m-%d %H:%M", time.localtime(r.start_wall_ns / 1e9))
    label = {"success": "✔ success", "failed": "✖ failed"}.get(r.label, "·")
    if r.status == "recording":
        label = "● rec"
    by = "mock" if r.operator == MOCK_OPERATOR else r.operator[:8] or "·"
    return (short_id, r.task, r.modality, by, label, date, f"{r.duration_s:.1f}",
            str(len(r.pauses)), str(r.infeasible_events))  # fmt: skip


def sort_key(column: str) -> Any:
    if column == "pauses":
        return lambda r: len(r.pauses)
    return lambda r: getattr(r, column)


def matches(r: EpisodeRecord, query: str) -> bool:
    """Every word of ``query`` appears in the id, task, modality, label, tags or notes;
    ``key=value`` words match that field exactly (``label=success``, ``tag=clutter``)."""
    for word in query.lower().split():
        if "=" in word:
            key, _, value = word.partition("=")
            if key == "tag":
                if value not in (t.lower() for t in r.tags):
                    return False
            elif str(getattr(r, key, "")).lower() != value:
                return False
            continue
        hay = " ".join((r.id, r.task, r.modality, r.operator, r.label, r.notes, *r.tags)).lower()
        if word not in hay:
            return False
    return True


def select(records: list[EpisodeRecord], query: str, column: str, reverse: bool) -> list[EpisodeRecord]:  # noqa: E501
    rows = [r for r in records if matches(r, query)]
    return sorted(rows, key=sort_key(column), reverse=reverse)


def rate_text(r: EpisodeRecord) -> str:
    """The achieved grid rate, ``9.4 Hz`` (``— Hz`` when unknown: recovered after a crash)."""
    return "— Hz" if r.achieved_rate_hz is None else f"{r.achieved_rate_hz:.1f} Hz"


def details(r: EpisodeRecord) -> str:
    pauses = ", ".join(f"{a:.1f}–{b:.1f}s {why}" for a, b, why in r.pauses[:4]) or "none"
    return "\n".join([
        f"{r.id}  [{r.status}{', in trash' if r.trashed else ''}]",
        f"{r.task} · {r.modality} · set {r.collection_set or '—'}",
        *([f"by {r.operator}"] if r.operator else []),
        f"{r.duration_s:.1f} s · {r.frames} fr · {r.size / 1e6:.1f} MB",
        f"rate {rate_text(r)} · {r.drops} drops",
        f"label {r.label} · tags {', '.join(r.tags) or '—'}",
        f"pauses: {pauses}",
        f"notes: {r.notes or '—'}",
        f"calibration {r.calibration_hash[:10]}" + (f" · error: {r.error}" if r.error else ""),
    ])  # fmt: skip


def parse_tags(text: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``"a b -c"`` → add (a, b), remove (c)."""
    words = text.replace(",", " ").split()
    add = tuple(w for w in words if not w.startswith("-"))
    remove = tuple(w[1:] for w in words if w.startswith("-") and len(w) > 1)
    return add, remove
