"""Checkpoints of a training run, all in safetensors (no pickle).

``RUN/model.safetensors``: the policy weights; its metadata holds the ACT config, the dataset
normalisation and rate, and the step. ``RUN/train_state.safetensors``: AdamW moments, the
schedule's step and the sampler's RNG state, so a resumed run continues the same trajectory.
Files are written to a temporary name and renamed, so a crash never leaves half a checkpoint.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from learning.act import ACT, ACTConfig, ConfigMismatchError
from learning.dataset import VIEWS
from learning.features import GRIPPER_FEATURES, POSE_FRAMES
from learning.normalization import DatasetStats

MODEL_FILE = "model.safetensors"
#: A 4x4 pose [m] as nested tuples (rows).
Pose = tuple[tuple[float, ...], ...]
STATE_FILE = "train_state.safetensors"


class CheckpointError(ValueError):
    """A run folder holds no usable checkpoint (missing file or unreadable metadata)."""


@dataclass(frozen=True)
class PolicyBundle:
    """What deployment needs: the model (eval mode), its config, the data it was trained on."""

    model: ACT
    config: ACTConfig
    data: DataInfo
    step: int


def _atomic_save(tensors: dict[str, torch.Tensor], path: Path, meta: dict[str, str]) -> None:
    tmp = path.with_suffix(".tmp")
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp), meta)
    os.replace(tmp, path)


def _metadata(path: Path) -> dict[str, str]:
    if not path.is_file():
        raise CheckpointError(f"{path.parent}: no checkpoint ({path.name} missing)")
    with safe_open(str(path), framework="pt") as f:
        return dict(f.metadata() or {})


@dataclass(frozen=True)
class DataInfo:
    """What the policy must know of its training data: normalisation, rate [Hz], stored image
    size (H, W) [px], whether joint actions existed, a typical start q [rad] (or None), the
    external camera's pose in the robot base frame during the recordings (4x4, or None), the
    frame of the TCP poses in states and actions and what the gripper entry holds
    (learning.features; checkpoints from before they were recorded: ``base``, ``opening``);
    views and their camera poses (below)."""

    stats: DatasetStats
    rate_hz: float
    stored_hw: tuple[int, int]
    joint_actions: bool
    start_q: tuple[float, ...] | None = None
    T_base_cam: Pose | None = None
    pose_frame: str = "base"
    gripper_feature: str = "opening"
    #: The image streams the policy takes, in its order (checkpoints before: ego, ext).
    views: tuple[str, ...] = VIEWS
    #: Each view's camera pose in the robot base frame during the recordings (4x4), where
    #: known (the egocentric view: the head's optical frame); deployment checks its cameras.
    view_poses: Mapping[str, Pose] = field(default_factory=dict)
    #: The tasks of the episodes it was trained on (checkpoints before: unknown, empty).
    tasks: tuple[str, ...] = ()
    #: A typical start TCP pose in ``pose_frame`` (4x4): where a policy without joint data
    #: (``start_q`` None) is started, by IK with the live calibration (None: unknown).
    start_pose: Pose | None = None

    def view_pose(self, view: str) -> Pose | None:
        """``view_poses[view]``; for ``ext`` in checkpoints before view poses, T_base_cam."""
        if view in self.view_poses:
            return self.view_poses[view]
        return self.T_base_cam if view == "ext" else None


def pose_tuple(T: Any) -> Pose:
    """A 4x4 pose as nested tuples of floats (what DataInfo holds)."""
    return tuple(tuple(float(v) for v in row) for row in T)


def save_model(run: Path, model: ACT, data: DataInfo, step: int) -> None:
    meta = {
        "config": json.dumps(model.config.to_dict()),
        "stats": json.dumps(data.stats.to_dict()),
        "rate_hz": str(data.rate_hz),
        "stored_hw": json.dumps(list(data.stored_hw)),
        "joint_actions": json.dumps(data.joint_actions),
        "start_q": json.dumps(data.start_q),
        "T_base_cam": json.dumps(
            None if data.T_base_cam is None else [list(r) for r in data.T_base_cam]
        ),
        "pose_frame": data.pose_frame,
        "gripper_feature": data.gripper_feature,
        "views": json.dumps(list(data.views)),
        "view_poses": json.dumps({v: [list(r) for r in T] for v, T in data.view_poses.items()}),
        "tasks": json.dumps(list(data.tasks)),
        "start_pose": json.dumps(
            None if data.start_pose is None else [list(r) for r in data.start_pose]
        ),
        "step": str(step),
    }
    _atomic_save(dict(model.state_dict()), Path(run) / MODEL_FILE, meta)


def read_config(run: Path) -> ACTConfig:
    meta = _metadata(Path(run) / MODEL_FILE)
    try:
        return ACTConfig.from_dict(json.loads(meta["config"]))
    except KeyError as exc:
        raise CheckpointError(f"{run}: checkpoint metadata lacks {exc}") from None


def _pose_or_none(text: str) -> Pose | None:
    T = json.loads(text)
    return None if T is None else pose_tuple(T)


def _tasks(meta: Mapping[str, str]) -> tuple[str, ...]:
    return tuple(str(t) for t in json.loads(meta.get("tasks", "[]")))


def read_tasks(run: Path) -> tuple[str, ...]:
    """The tasks of the episodes RUN's policy was trained on (empty for checkpoints from before
    they were recorded), read from the checkpoint's metadata without loading the model."""
    return _tasks(_metadata(Path(run) / MODEL_FILE))


def load_weights(model: ACT, run: Path) -> None:
    """Load RUN's weights into ``model``; ConfigMismatchError when its config differs."""
    saved = read_config(run)
    if saved.architecture() != model.config.architecture():
        diff = {
            k: (v, model.config.architecture()[k])
            for k, v in saved.architecture().items()
            if model.config.architecture()[k] != v
        }
        raise ConfigMismatchError(
            f"{run}: checkpoint was trained with another config; differs (saved, wanted): {diff}"
        )
    state = load_file(str(Path(run) / MODEL_FILE))
    model.load_state_dict(state, strict=True)


def load_policy(run: Path, device: str | torch.device = "cpu") -> PolicyBundle:
    """The trained policy of a run folder, ready for inference."""
    run = Path(run)
    meta = _metadata(run / MODEL_FILE)
    config = read_config(run)
    model = ACT(config.replace(pretrained_backbone=None))
    load_weights(model, run)
    try:
        stats = DatasetStats.from_dict(json.loads(meta["stats"]))
        h, w = json.loads(meta["stored_hw"])
        start = json.loads(meta.get("start_q", "null"))
        cam = json.loads(meta.get("T_base_cam", "null"))
        data = DataInfo(
            stats,
            float(meta["rate_hz"]),
            (int(h), int(w)),
            bool(json.loads(meta["joint_actions"])),
            None if start is None else tuple(float(v) for v in start),
            None if cam is None else tuple(tuple(float(v) for v in r) for r in cam),
            meta.get("pose_frame", "base"),
            meta.get("gripper_feature", "opening"),
            tuple(str(v) for v in json.loads(meta.get("views", json.dumps(list(VIEWS))))),
            {str(v): pose_tuple(T) for v, T in json.loads(meta.get("view_poses", "{}")).items()},
            _tasks(meta),
            _pose_or_none(meta.get("start_pose", "null")),
        )
    except KeyError as exc:
        raise CheckpointError(f"{run}: checkpoint metadata lacks {exc}") from None
    if data.pose_frame not in POSE_FRAMES:
        raise CheckpointError(f"{run}: unknown pose frame {data.pose_frame!r} in the metadata")
    if data.gripper_feature not in GRIPPER_FEATURES:
        raise CheckpointError(f"{run}: unknown gripper feature {data.gripper_feature!r}")
    if len(data.views) != config.n_views:
        raise ConfigMismatchError(f"{run}: views {list(data.views)} but the model takes "
                                  f"{config.n_views}")  # fmt: skip
    if stats.state.dim != config.state_dim or stats.action.dim != config.action_dim:
        raise ConfigMismatchError(f"{run}: normalisation dims do not match the model config")
    return PolicyBundle(model.to(device).eval(), config, data, int(meta["step"]))


def save_train_state(
    run: Path, optimizer: torch.optim.Optimizer, step: int, generator: torch.Generator
) -> None:
    """Optimiser moments (flattened ``opt.<param>.<key>``), step and sampler RNG."""
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {
        "rng": generator.get_state(),
        "cpu_rng": torch.get_rng_state(),
    }
    for pid, st in sd["state"].items():
        for key, value in st.items():
            tensors[f"opt.{pid}.{key}"] = torch.as_tensor(value)
    meta = {"param_groups": json.dumps(sd["param_groups"]), "step": str(step)}
    _atomic_save(tensors, Path(run) / STATE_FILE, meta)


def load_train_state(
    run: Path, optimizer: torch.optim.Optimizer, generator: torch.Generator
) -> int:
    """Restore what ``save_train_state`` wrote; returns the step to continue from."""
    path = Path(run) / STATE_FILE
    meta = _metadata(path)
    tensors = load_file(str(path))
    state: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        if name.startswith("opt."):
            _, pid, key = name.split(".", 2)
            state.setdefault(int(pid), {})[key] = value
    groups = json.loads(meta["param_groups"])
    current = optimizer.state_dict()["param_groups"]
    if [len(g["params"]) for g in groups] != [len(g["params"]) for g in current]:
        raise ConfigMismatchError(f"{run}: optimiser state is for another model")
    device = next(iter(optimizer.param_groups[0]["params"])).device
    for st in state.values():
        for key in ("exp_avg", "exp_avg_sq"):
            if key in st:
                st[key] = st[key].to(device)
    optimizer.load_state_dict({"state": state, "param_groups": groups})
    generator.set_state(tensors["rng"])
    torch.set_rng_state(tensors["cpu_rng"])
    return int(meta["step"])
