"""A mock world that hides its calibration keeps one lab set-up across episodes (robot base,
camera and board stay where they were calibrated; objects and operator change)."""

from __future__ import annotations

import numpy as np
import pytest

from hal.errors import ConfigError
from hal.mock.world import MockWorld, WorldConfig


def _setup(w: MockWorld) -> list[np.ndarray]:
    return [w.T_world_base.copy(), w.T_world_cam.copy(), w.T_world_board.copy()]


def test_a_hidden_world_keeps_its_set_up_and_changes_the_objects() -> None:
    w = MockWorld(WorldConfig(seed=3, reveal_calibration=False))
    first, objects = _setup(w), [o.T_world.copy() for o in w.objects]
    w.reset(7)
    assert all(np.array_equal(a, b) for a, b in zip(first, _setup(w), strict=True))
    assert not all(np.allclose(a, o.T_world) for a, o in zip(objects, w.objects, strict=True))
    # the episode's objects are those a revealing world draws for the same seed
    open_world = MockWorld(WorldConfig(seed=7))
    pairs = zip(open_world.objects, w.objects, strict=True)
    assert all(np.array_equal(a.T_world, b.T_world) for a, b in pairs)
    # and the set-up is the one the configured seed's own first episode has
    assert all(np.array_equal(a, b) for a, b in
               zip(_setup(MockWorld(WorldConfig(seed=3))), first, strict=True))  # fmt: skip


def test_a_revealing_world_jitters_its_set_up_per_episode_unless_fixed() -> None:
    w = MockWorld(WorldConfig(seed=3))
    first = _setup(w)
    w.reset(7)
    assert not any(np.allclose(a, b) for a, b in zip(first[:2], _setup(w)[:2], strict=True))
    fixed = MockWorld(WorldConfig(seed=3, setup_seed=3))
    fixed.reset(7)
    assert all(np.array_equal(a, b) for a, b in zip(first, _setup(fixed), strict=True))


def test_a_replay_from_the_stored_description_rebuilds_the_episode_and_its_set_up() -> None:
    """The episode's stored world (``describe``) is what a replay rebuilds: the set-up of the
    configured seed, the objects of the episode's seed (was: the episode seed's own set-up)."""
    w = MockWorld(WorldConfig(seed=3, reveal_calibration=False))
    w.reset(7)
    replay = MockWorld(WorldConfig.from_dict(w.describe()))
    assert all(np.array_equal(a, b) for a, b in zip(_setup(w), _setup(replay), strict=True))
    pairs = zip(w.objects, replay.objects, strict=True)
    assert all(np.array_equal(a.T_world, b.T_world) for a, b in pairs)


def test_setup_seed_must_be_an_integer() -> None:
    with pytest.raises(ConfigError, match="setup_seed"):
        WorldConfig.from_dict({"setup_seed": "yes"})
