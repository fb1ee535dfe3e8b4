"""A tiny trained checkpoint, a small mock world and a deliberately slow host for the
deployment tests (CLI, console, library)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import torch

from hal.mock.world import MockWorld
from learning import features
from learning.act import preset
from learning.dataset import write_dataset
from learning.deploy.policy import Observation, PolicyRunner
from learning.synthetic import synthetic_episode
from learning.train import TrainOptions, train

#: The mock world rendered small: the dry runs check the loop, not the images.
SMALL_WORLD_HAL = "[hal.world]\nwidth = 160\nheight = 120\nseed = 3\n"

#: How long the slowed host spends on each external render [s]: more than the 200 ms watchdog,
#: so a wall-clock loop over the mock world stops "stale" on its first tick.
SLOW_RENDER_S = 0.25


def tiny_checkpoint(root: Path) -> Path:
    """Train one step on three synthetic episodes; returns the run folder."""
    torch.set_num_threads(1)
    eps = [synthetic_episode(f"e{i}", steps=25, hw=(96, 128), seed=i) for i in range(3)]
    write_dataset(root / "ds", eps, 10.0)
    run = root / "run"
    config = preset("cpu").replace(batch_size=2, view_rotation_deg=0.0)  # synthetic: no intrinsics
    train(TrainOptions(root / "ds", run, config, steps=1, save_every=1, log_every=1))
    return run


def gentle_chunk(obs: Observation) -> np.ndarray:
    """A chunk (10, 16) that moves the base joint 0.05 rad from where the robot is: whatever
    the untrained weights would do, the run tests the loop and the gate, not the policy."""
    v = features.step_vector(obs.robot.q, obs.robot.T_base_tcp, 1.0)
    chunk = np.repeat(v[None], 10, 0)
    chunk[:, 0] += np.linspace(0.005, 0.05, 10)
    return chunk


def slow_host(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every external render takes SLOW_RENDER_S longer and the policy predicts gentle_chunk
    after a 0.3 s think: a machine far too busy for a 25 Hz wall-clock loop."""
    render = MockWorld.render_external

    def slow_render(self: MockWorld):  # type: ignore[no-untyped-def]
        frame = render(self)
        time.sleep(SLOW_RENDER_S)
        return frame

    def slow_predict(self: PolicyRunner, obs: Observation) -> np.ndarray:
        time.sleep(0.3)
        return gentle_chunk(obs)

    monkeypatch.setattr(MockWorld, "render_external", slow_render)
    monkeypatch.setattr(PolicyRunner, "predict", slow_predict)
