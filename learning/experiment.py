"""The paper's comparison on the mock world, as a resumable experiment (``armimic experiment``).

A *cell* is one row of the table: a kind of training data (``DATA_KINDS``) with N demos of a task.
Each cell runs four stages — recorded, processed, trained, evaluated — and a stage that finished
is never recomputed: its outputs live in the work folder and a small JSON state file, written
atomically after every stage (and after every episode recorded and every rollout evaluated),
says what is done. Interrupt a run and start it again with the same arguments: it continues.

Work folder layout::

    WORK/data/                          one episode store for every recording of the experiment
    WORK/recordings/<task>-<modality>-s<seed>-n<N>[-noego].json   a recording set's state
    WORK/cells/<task>-<data>-s<seed>-n<N>-k<steps>-<views>[-rot<deg>]/state.json, dataset/, run/

Views: the image streams the policies see (default the external camera only: deployment has
no moving head, and a two-view policy trained on one fails for want of it, docs/experiments.md);
egocentric images are rendered while recording only when a cell needs them.

Seeds: the experiment seed S picks the recording world seeds, ``RECORD_BASE + S * SEED_STRIDE``
onwards (hand-only demos from ``HAND_OFFSET`` further on, so a mixed cell's hand demos are other
scenes than its robot demos; teleop demos use the robot demos' scenes); evaluation rollouts use
``EVAL_BASE + S * SEED_STRIDE`` onwards, disjoint from every recording seed. Collection time of
an episode: its recorded duration (first to last sample, pauses included) [s].
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from learning.act import preset
from learning.checkpoint import STATE_FILE, load_policy
from learning.eval import Rollout, run_rollout
from learning.processing.build import build_dataset
from learning.train import TrainOptions, train
from sessions.collect import record_episodes
from sessions.store import EpisodeStore

DATA_KINDS = ("teleop", "robot", "mixed", "hand")
HAND_OFFSET = 5_000
#: The recordings each kind of cell trains on: (modality, seed offset).
SOURCES: dict[str, tuple[tuple[str, int], ...]] = {
    "teleop": (("teleop", 0),),
    "robot": (("robot", 0),),
    "mixed": (("robot", 0), ("hand", HAND_OFFSET)),
    "hand": (("hand", HAND_OFFSET),),
}
RECORD_BASE = 100_000
EVAL_BASE = 10_000_000
SEED_STRIDE = 10_000
STAGES = ("recorded", "processed", "trained", "evaluated")
#: Two-sided 95 % normal quantile for the Wilson interval.
Z95 = 1.959964

Progress = Callable[[str], None]


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate of ``successes`` in ``n`` trials (0..1 bounds)."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes} of {n}")
    p = successes / n
    d = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class ExperimentSpec:
    """What to run: task, demos N per source, experiment seed, evaluation rollouts R,
    training steps (None: the cpu preset's), the cells (``DATA_KINDS``), the work folder, the
    policy's views (``ext``, ``ego``), view rotation [deg] (None: the cpu preset's), the
    training device."""

    task: str
    demos: int
    seed: int
    rollouts: int
    work: Path
    steps: int | None = None
    data: tuple[str, ...] = DATA_KINDS
    views: tuple[str, ...] = ("ext",)
    view_rotation: float | None = None
    device: str = "auto"
    max_time_s: float = 40.0

    def __post_init__(self) -> None:
        bad = [d for d in self.data if d not in DATA_KINDS]
        if bad or not self.data:
            raise ValueError(f"unknown data kind(s) {bad}; valid: {', '.join(DATA_KINDS)}")
        if not 1 <= self.demos < HAND_OFFSET:
            raise ValueError(f"demos must be in 1..{HAND_OFFSET - 1}, got {self.demos}")
        if self.rollouts < 1 or (self.steps is not None and self.steps < 1):
            raise ValueError(f"rollouts and steps must be >= 1, got {self.rollouts}, {self.steps}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if (
            not self.views
            or set(self.views) - {"ext", "ego"}
            or len(set(self.views)) < len(self.views)
        ):
            raise ValueError(f"views must be ext and/or ego, each once, got {list(self.views)}")

    @property
    def ego(self) -> bool:
        """Whether the recordings need egocentric images (the mock renders them slowly)."""
        return "ego" in self.views

    def record_seed(self, offset: int) -> int:
        """World seed of the first demo of a source at ``offset``."""
        return RECORD_BASE + self.seed * SEED_STRIDE + offset

    @property
    def eval_seed(self) -> int:
        """World seed of the first evaluation rollout."""
        return EVAL_BASE + self.seed * SEED_STRIDE


@dataclass(frozen=True)
class CellResult:
    """One row of the table. demos: recorded per source; used: episodes trained on (the demos
    the mock judged failed are left out), by modality; success_rate over ``rollouts``, with
    its Wilson 95 % interval; collection_s: mean collection time per recorded episode [s]."""

    data: str
    task: str
    demos: int
    seed: int
    steps: int
    used: dict[str, int]
    success_rate: float
    successes: int
    rollouts: int
    ci95: tuple[float, float]
    collection_s: float
    eval_seed: int
    work: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class StageFile:
    """A JSON object on disk, rewritten atomically (temp file + ``os.replace``) on every change."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data: dict[str, Any] = json.loads(path.read_text()) if path.exists() else {}

    def save(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(self.data, indent=1))
        os.replace(tmp, self.path)


def _record(spec: ExperimentSpec, modality: str, offset: int, store_dir: Path,
            say: Progress) -> dict[str, Any]:  # fmt: skip
    """The recording set's state, recording the demos it still lacks one at a time."""
    name = f"{spec.task}-{modality}-s{spec.seed}-n{spec.demos}{'' if spec.ego else '-noego'}"
    state = StageFile(spec.work / "recordings" / f"{name}.json")
    if state.data.get("recorded"):
        return state.data
    eps: list[dict[str, Any]] = state.data.setdefault("episodes", [])
    first = spec.record_seed(offset)
    for i in range(len(eps), spec.demos):
        r = record_episodes(spec.task, 1, modality=modality, seed=first + i,
                            data_dir=str(store_dir), images=spec.ego)[0]  # fmt: skip
        eps.append({"id": r.record.id, "seed": first + i, "collection_s": r.record.duration_s,
                    "success": r.human_success})  # fmt: skip
        state.save()
        say(f"{name}: recorded {i + 1}/{spec.demos} ({r.record.duration_s:.1f} s)")
    state.data["recorded"] = True
    state.save()
    return state.data


def _cell_name(spec: ExperimentSpec, data: str, steps: int, rotation: float) -> str:
    rot = f"-rot{rotation:g}" if rotation else ""
    return f"{spec.task}-{data}-s{spec.seed}-n{spec.demos}-k{steps}-{'+'.join(spec.views)}{rot}"


def run_cell(spec: ExperimentSpec, data: str, say: Progress = lambda _: None) -> CellResult:
    """Run (or continue) one cell through its stages (module docstring)."""
    config = preset("cpu")
    if spec.view_rotation is not None:
        config = config.replace(view_rotation_deg=spec.view_rotation)
    steps = config.steps if spec.steps is None else spec.steps
    cell = spec.work / "cells" / _cell_name(spec, data, steps, config.view_rotation_deg)
    state = StageFile(cell / "state.json")
    store_dir = spec.work / "data"
    sets = [_record(spec, m, off, store_dir, say) for m, off in SOURCES[data]]
    episodes = [e for s in sets for e in s["episodes"]]
    if "recorded" not in state.data:
        state.data["recorded"] = {"episodes": len(episodes)}
        state.save()
    if "processed" not in state.data:
        with EpisodeStore(store_dir) as store:
            records = [store.get(e["id"]) for e in episodes if e["success"] is not False]
            summary = build_dataset(store, records, cell / "dataset", workers=1,
                                    views=list(spec.views))  # fmt: skip
        state.data["processed"] = {"episodes": summary["episodes"],
                                   "modalities": summary["modalities"]}  # fmt: skip
        state.save()
        say(f"{cell.name}: processed {summary['episodes']} episodes {summary['modalities']}")
    if "trained" not in state.data:
        run = cell / "run"
        opts = TrainOptions(cell / "dataset", run, config, steps=steps, seed=spec.seed,
                            device=spec.device, resume=(run / STATE_FILE).exists())  # fmt: skip
        result = train(opts)
        state.data["trained"] = {"steps": result.steps_done, "final_loss": result.final_loss,
                                 "modalities": result.modalities}  # fmt: skip
        state.save()
        say(f"{cell.name}: trained {steps} steps, loss {result.final_loss:.4f}")
    evaluated = _evaluate(spec, cell, state, say)
    k = sum(r["success"] for r in evaluated)
    return CellResult(
        data=data, task=spec.task, demos=spec.demos, seed=spec.seed, steps=steps,
        used=dict(state.data["processed"]["modalities"]), success_rate=k / spec.rollouts,
        successes=k, rollouts=spec.rollouts, ci95=wilson_interval(k, spec.rollouts),
        collection_s=sum(e["collection_s"] for e in episodes) / len(episodes),
        eval_seed=spec.eval_seed, work=str(cell),
    )  # fmt: skip


def _evaluate(spec: ExperimentSpec, cell: Path, state: StageFile,
              say: Progress) -> list[dict[str, Any]]:  # fmt: skip
    """The cell's rollouts, running those not yet saved (one state write per rollout)."""
    done: list[dict[str, Any]] = state.data.setdefault("rollouts", [])
    if len(done) < spec.rollouts:
        bundle = load_policy(cell / "run")
        for i in range(len(done), spec.rollouts):
            r: Rollout = run_rollout(bundle, spec.task, spec.eval_seed + i, spec.max_time_s)
            done.append(asdict(r))
            state.save()
            say(f"{cell.name}: rollout {i + 1}/{spec.rollouts} {r.end}")
    state.data["evaluated"] = {"rollouts": spec.rollouts}
    state.save()
    return done[: spec.rollouts]


def run_experiment(
    spec: ExperimentSpec, say: Progress = lambda _: None,
    on_cell: Callable[[CellResult], None] | None = None,
) -> list[CellResult]:  # fmt: skip
    """Every cell of ``spec.data`` in turn (see ``run_cell``)."""
    results = []
    for data in spec.data:
        results.append(run_cell(spec, data, say))
        if on_cell is not None:
            on_cell(results[-1])
    return results


def table(results: list[CellResult]) -> str:
    """The issue's table in Markdown: success with its 95 % interval, collection time."""
    labels = {"teleop": "teleop, {n} demos", "robot": "robot overlay, {n} demos",
              "mixed": "robot overlay {n} + hand-only {n}",
              "hand": "hand-only {n} (IK at deployment)"}  # fmt: skip
    rows = ["| data | success | 95 % CI | collection time / episode |", "|---|---|---|---|"]
    for r in results:
        lo, hi = r.ci95
        rows.append(f"| {r.task}: {labels[r.data].format(n=r.demos)} | "
                    f"{r.successes}/{r.rollouts} ({100 * r.success_rate:.0f} %) | "
                    f"{100 * lo:.0f}–{100 * hi:.0f} % | {r.collection_s:.1f} s |")  # fmt: skip
    return "\n".join(rows)
