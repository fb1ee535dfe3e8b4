"""`armimic experiment`'s runner: seeds, Wilson intervals, and resuming without recomputing."""

from __future__ import annotations

import json

import pytest

from learning import experiment
from learning.experiment import ExperimentSpec, run_cell, wilson_interval


def test_wilson_interval_against_known_values():
    lo, hi = wilson_interval(7, 20)
    assert lo == pytest.approx(0.1812, abs=1e-3) and hi == pytest.approx(0.5671, abs=1e-3)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)


def test_recording_and_evaluation_seeds_are_disjoint(tmp_path):
    spec = ExperimentSpec("pickplace", demos=100, seed=3, rollouts=200, work=tmp_path)
    recorded = {spec.record_seed(off) + i for _, off in
                {s for src in experiment.SOURCES.values() for s in src} for i in range(100)}
    evaluated = set(range(spec.eval_seed, spec.eval_seed + 200))
    assert len(recorded) == 200 and not recorded & evaluated
    with pytest.raises(ValueError, match="unknown data kind"):
        ExperimentSpec("pickplace", 2, 0, 1, tmp_path, data=("vr",))
    with pytest.raises(ValueError, match="views must be ext and/or ego"):
        ExperimentSpec("pickplace", 2, 0, 1, tmp_path, views=("ext", "ext"))


class StageInterruptedError(RuntimeError):
    pass


def test_an_interrupted_cell_continues_without_recomputing_finished_stages(tmp_path, monkeypatch):
    calls = {"record": 0, "process": 0, "train": 0, "rollout": 0}

    def counted(name, fn, fail=False):
        def wrapper(*a, **k):
            calls[name] += 1
            if fail:
                raise StageInterruptedError(name)
            return fn(*a, **k)
        return wrapper

    real = {n: getattr(experiment, n) for n in
            ("record_episodes", "build_dataset", "train", "run_rollout")}  # fmt: skip
    monkeypatch.setattr(experiment, "record_episodes", counted("record", real["record_episodes"]))
    monkeypatch.setattr(experiment, "build_dataset", counted("process", real["build_dataset"]))
    # killed as training starts, after recording and processing finished
    monkeypatch.setattr(experiment, "train", counted("train", real["train"], fail=True))
    monkeypatch.setattr(experiment, "run_rollout", counted("rollout", real["run_rollout"]))
    spec = ExperimentSpec("pickplace", demos=2, seed=0, rollouts=1, work=tmp_path, steps=3,
                          data=("robot",), max_time_s=1.0)  # fmt: skip
    with pytest.raises(StageInterruptedError):
        run_cell(spec, "robot")
    assert calls == {"record": 2, "process": 1, "train": 1, "rollout": 0}
    cell = next((tmp_path / "cells").iterdir())
    recordings = next((tmp_path / "recordings").iterdir())
    kept = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in
            (recordings, cell / "dataset" / "manifest.json", cell / "dataset" / "stats.json")}

    # the rerun goes on with training
    monkeypatch.setattr(experiment, "train", counted("train", real["train"]))
    result = run_cell(spec, "robot")
    assert calls == {"record": 2, "process": 1, "train": 2, "rollout": 1}
    for p, (mtime, data) in kept.items():
        assert (p.stat().st_mtime_ns, p.read_bytes()) == (mtime, data), p
    assert result.rollouts == 1 and set(result.used) == {"robot"} and result.used["robot"] <= 2
    # the default policy sees the external camera only; no egocentric image was rendered
    manifest = json.loads((cell / "dataset" / "manifest.json").read_text())
    assert manifest["views"] == ["ext"] and cell.name.endswith("-ext-rot3")  # the cpu preset's
    assert recordings.name.endswith("-noego.json")
    assert result.collection_s > 0 and 0.0 <= result.ci95[0] <= result.ci95[1] <= 1.0

    # a third run recomputes nothing at all
    kept = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in (cell / "run").iterdir()}
    again = run_cell(spec, "robot")
    for p, (mtime, data) in kept.items():
        assert (p.stat().st_mtime_ns, p.read_bytes()) == (mtime, data), p
    assert calls == {"record": 2, "process": 1, "train": 2, "rollout": 1}
    assert again == result
