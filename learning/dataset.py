"""The processed dataset folder, and the chunked torch dataset that training reads.

Layout of ``DATASET/``::

    manifest.json        version, rate_hz, views, image size, step layout, pose frame of the
                         TCP poses (``camera`` or ``base``, learning.features), what the
                         gripper entry holds (``command`` or ``opening``), episodes used
    stats.json           shared normalisation (learning.normalization.DatasetStats)
    episodes/<id>.npz    steps (T, 16) float32, step_valid (16,) bool, t_s (T,) float64,
                         <view>_jpeg (concatenated JPEG bytes) + <view>_offsets (T+1,) int64;
                         optionally <view>_robotline_jpeg/_offsets (see below)

Images are stored processed (masks and red line already drawn) as JPEG at the dataset's size.

Recordings made with the virtual robot show the operator's arm, so their red line runs from the
wrist to the shoulder, while a deployment image shows the real robot with its line from the TCP
to the third-last joint. Such episodes also store a *robot-line* variant of each image (same
masks, the line drawn along the virtual robot, as deployment draws it); ``ChunkDataset`` samples
both variants, so the policy learns the arm's line in either form and meets at deployment a kind
of image it has seen.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from numpy.typing import NDArray

from hal.jpeg import encode_jpeg
from learning import features
from learning.normalization import DatasetStats, Normalizer

VERSION = 1
#: The views of a dataset made before views were data, and the default of ``Episode.views``
#: (the view names of ``sessions.align.AlignedEpisode.views``; the manifest lists a dataset's).
VIEWS = ("ego", "ext")
#: Suffix of the stored robot-line variant of a view (see the module docstring).
ALT_SUFFIX = "_robotline"


def alt_view(view: str) -> str:
    """Key of the robot-line variant of ``view``."""
    return view + ALT_SUFFIX


class DatasetError(ValueError):
    """A dataset folder is missing, incomplete or inconsistent (the message says what and where)."""


@dataclass(frozen=True)
class Episode:
    """One processed episode. images[view]: (T, H, W, 3) uint8 RGB; steps (T, 16) float.
    images may also hold the robot-line variants (``alt_view(view)``) of every view."""

    episode_id: str
    task: str
    modality: str
    t_s: NDArray[np.float64]
    steps: NDArray[np.float64]
    step_valid: NDArray[np.bool_]
    images: dict[str, NDArray[np.uint8]]
    #: The external camera's pose in the robot base frame (4x4) when recorded, or None.
    T_base_cam: NDArray[np.float64] | None = None
    #: The image streams, in the order the policy stacks them.
    views: tuple[str, ...] = VIEWS
    #: Each view's camera pose in the robot base frame (4x4) at the first step, where known.
    view_poses: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    #: Each view's pinhole intrinsics (fx, fy, cx, cy) divided by the image's (W, H, W, H), so
    #: they hold at any resize (learning.augment.view_rotation needs them), where known.
    view_intrinsics: dict[str, tuple[float, float, float, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.steps)
        if self.steps.shape != (n, features.DIM) or n < 2:
            raise DatasetError(
                f"episode {self.episode_id}: steps must be (T>=2, {features.DIM}), "
                f"got {self.steps.shape}"
            )
        if not np.all(np.isfinite(self.steps)):
            raise DatasetError(f"episode {self.episode_id}: steps contain NaN or inf")
        if not self.views:
            raise DatasetError(f"episode {self.episode_id}: no image views")
        alts = [alt_view(v) in self.images for v in self.views]
        if any(alts) and not all(alts):
            raise DatasetError(f"episode {self.episode_id}: robot-line variant of only some views")
        for view in (*self.views, *(alt_view(v) for v in self.views if all(alts))):
            if view not in self.images:
                raise DatasetError(f"episode {self.episode_id}: missing image stream {view!r}")
            if len(self.images[view]) != n:
                raise DatasetError(
                    f"episode {self.episode_id}: {view} has {len(self.images[view])} frames, "
                    f"steps has {n}"
                )


def encode_jpegs(
    frames: NDArray[np.uint8], quality: int = 90
) -> tuple[NDArray[np.uint8], NDArray[np.int64]]:
    """(T, H, W, 3) RGB -> concatenated JPEG bytes and (T+1,) offsets."""
    try:
        blobs = [np.frombuffer(encode_jpeg(f, quality), np.uint8) for f in frames]
    except ValueError as exc:
        raise DatasetError(str(exc)) from exc
    offsets = np.cumsum([0, *(len(b) for b in blobs)]).astype(np.int64)
    return np.concatenate(blobs) if blobs else np.zeros(0, np.uint8), offsets


def decode_jpeg(data: NDArray[np.uint8], offsets: NDArray[np.int64], i: int) -> NDArray[np.uint8]:
    """Frame i of a concatenated JPEG stream -> (H, W, 3) RGB uint8."""
    img = cv2.imdecode(data[offsets[i] : offsets[i + 1]], cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(f"frame {i}: corrupt JPEG")
    return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), np.uint8)


def resize_for_model(img: NDArray[np.uint8], hw: tuple[int, int]) -> NDArray[np.uint8]:
    """Stored image -> the model's input size (the same call in training and deployment)."""
    h, w = hw
    if img.shape[:2] == (h, w):
        return img
    return np.asarray(cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA))


def jpeg_roundtrip(img: NDArray[np.uint8], quality: int = 90) -> NDArray[np.uint8]:
    """What storing an image in a dataset does to it (deployment applies it to live images)."""
    data, off = encode_jpegs(img[None], quality)
    return decode_jpeg(data, off, 0)


def write_dataset(
    root: Path,
    episodes: list[Episode],
    rate_hz: float,
    extra: dict[str, Any] | None = None,
    pose_frame: str = "base",
    gripper_feature: str = "command",
) -> DatasetStats:
    """Write ``episodes`` and their shared normalisation into ``root``; returns the stats.
    ``pose_frame``: the frame the episodes' TCP poses are in (recorded in the manifest; the
    ``camera`` frame needs every episode's camera pose); ``gripper_feature``: what the gripper
    entry holds (learning.features.GRIPPER_FEATURES)."""
    features.check_pose_frame(pose_frame)
    if gripper_feature not in features.GRIPPER_FEATURES:
        raise DatasetError(f"unknown gripper feature {gripper_feature!r}")
    if pose_frame == "camera":
        blind = [e.episode_id for e in episodes if e.T_base_cam is None]
        if blind:
            raise DatasetError(f"poses in the camera frame but no camera pose for {blind[:5]}")
    if not episodes:
        raise DatasetError("no episodes to write")
    views = episodes[0].views
    other = next((e for e in episodes if e.views != views), None)
    if other is not None:
        raise DatasetError(f"episode {other.episode_id} has views {list(other.views)}, "
                           f"{episodes[0].episode_id} has {list(views)}")  # fmt: skip
    root = Path(root)
    (root / "episodes").mkdir(parents=True, exist_ok=True)
    valid = [e.step_valid for e in episodes]
    stats = DatasetStats(
        state=Normalizer.fit([e.steps for e in episodes], valid),
        action=Normalizer.fit([e.steps[1:] for e in episodes], valid),
    )
    entries = []
    for e in episodes:
        arrays: dict[str, NDArray[Any]] = {
            "steps": e.steps.astype(np.float32),
            "step_valid": e.step_valid,
            "t_s": e.t_s,
        }
        for view in (*views, *(alt_view(v) for v in views)):
            if view in e.images:
                arrays[f"{view}_jpeg"], arrays[f"{view}_offsets"] = encode_jpegs(e.images[view])
        np.savez(root / "episodes" / f"{e.episode_id}.npz", allow_pickle=False, **arrays)
        entries.append(
            {
                "id": e.episode_id,
                "task": e.task,
                "modality": e.modality,
                "steps": len(e.steps),
                "has_joints": bool(e.step_valid[features.Q].all()),
                "robot_line_variant": alt_view(views[0]) in e.images,
                "T_base_cam": None if e.T_base_cam is None else np.asarray(e.T_base_cam).tolist(),
                "view_poses": {v: np.asarray(T).tolist() for v, T in e.view_poses.items()},
                "view_intrinsics": {v: [float(x) for x in k] for v, k in e.view_intrinsics.items()},
            }
        )
    h, w = episodes[0].images[views[0]].shape[1:3]
    manifest = {
        "version": VERSION,
        "rate_hz": rate_hz,
        "views": list(views),
        "image_hw": [int(h), int(w)],
        "step_names": list(features.NAMES),
        "pose_frame": pose_frame,
        "gripper": gripper_feature,
        "episodes": entries,
        **(extra or {}),
    }
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    (root / "stats.json").write_text(json.dumps(stats.to_dict()))
    return stats


@dataclass(frozen=True)
class LoadedEpisode:
    """t_s: step times [s] from the recording's first step (a segment after a pause starts > 0)."""

    steps: NDArray[np.float32]
    step_valid: NDArray[np.bool_]
    jpeg: dict[str, tuple[NDArray[np.uint8], NDArray[np.int64]]]
    t_s: NDArray[np.float64]
    views: tuple[str, ...] = VIEWS

    @property
    def has_alt(self) -> bool:
        """Whether the robot-line variants of the views are stored."""
        return all(alt_view(v) in self.jpeg for v in self.views)


def read_manifest(root: Path) -> dict[str, Any]:
    """The manifest of a dataset folder, checked; raises DatasetError saying what is wrong."""
    root = Path(root)
    path = root / "manifest.json"
    if not path.is_file():
        raise DatasetError(f"{root}: not a dataset (no manifest.json); run `armimic process`")
    manifest = json.loads(path.read_text())
    if manifest.get("version") != VERSION:
        raise DatasetError(f"{path}: version {manifest.get('version')}, expected {VERSION}")
    views = manifest.get("views")
    if not isinstance(views, list) or not views or not all(isinstance(v, str) for v in views):
        raise DatasetError(f"{path}: 'views' must list the image streams, got {views!r}")
    if manifest.get("step_names") != list(features.NAMES):
        raise DatasetError(
            f"{path}: step layout {manifest.get('step_names')} is not {features.NAMES}"
        )
    frame = manifest.get("pose_frame", "base")
    if frame not in features.POSE_FRAMES:
        raise DatasetError(
            f"{path}: pose_frame {frame!r} is not one of {', '.join(features.POSE_FRAMES)}"
        )
    grip = manifest.get("gripper", "opening")
    if grip not in features.GRIPPER_FEATURES:
        raise DatasetError(
            f"{path}: gripper {grip!r} is not one of {', '.join(features.GRIPPER_FEATURES)}"
        )
    if not manifest.get("episodes"):
        raise DatasetError(f"{path}: no episodes")
    return manifest


def read_stats(root: Path) -> DatasetStats:
    path = Path(root) / "stats.json"
    if not path.is_file():
        raise DatasetError(f"{root}: missing stats.json")
    return DatasetStats.from_dict(json.loads(path.read_text()))


def load_episode(root: Path, episode_id: str, views: tuple[str, ...] = VIEWS) -> LoadedEpisode:
    """Arrays of one stored episode with image streams ``views`` (the manifest's); raises
    DatasetError naming a missing file or stream."""
    path = Path(root) / "episodes" / f"{episode_id}.npz"
    if not path.is_file():
        raise DatasetError(f"{path}: episode file listed in the manifest is missing")
    with np.load(path) as z:
        for key in (
            "steps",
            "step_valid",
            *(f"{v}_{k}" for v in views for k in ("jpeg", "offsets")),
        ):
            if key not in z:
                raise DatasetError(f"{path}: missing array {key!r}")
        steps = z["steps"]
        if not np.all(np.isfinite(steps)):
            raise DatasetError(f"{path}: steps contain NaN or inf")
        keys = [*views, *(alt_view(v) for v in views)]
        jpeg = {v: (z[f"{v}_jpeg"], z[f"{v}_offsets"]) for v in keys if f"{v}_jpeg" in z}
        for v, (_, off) in jpeg.items():
            if len(off) != len(steps) + 1:
                raise DatasetError(f"{path}: {v} has {len(off) - 1} frames, steps has {len(steps)}")
        t_s = z["t_s"] if "t_s" in z else np.zeros(len(steps))
        return LoadedEpisode(steps, z["step_valid"].astype(bool), jpeg, t_s, views)


def chunk_at(
    steps: NDArray[np.floating], t: int, h: int
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Actions after step t: steps[t+1 .. t+h], padded with the last step; is_pad (h,) bool."""
    future = np.asarray(steps[t + 1 : t + 1 + h], dtype=np.float64)
    n = len(future)
    is_pad = np.arange(h) >= n
    if n < h:
        fill = np.asarray(steps[-1], np.float64)[None].repeat(h - n, 0)
        future = np.concatenate([future, fill]) if n else fill
    return future, is_pad


def relative_position_normalizer(
    action: Normalizer, episodes: list[LoadedEpisode], chunk_size: int
) -> Normalizer:
    """``action`` with its TCP position dims refitted to the offsets a relative chunk holds:
    steps[t+k] - steps[t] for every step t and 1 <= k <= chunk_size inside the episode (padding
    is masked out of the loss, so it does not count)."""
    offsets = [
        p[k:] - p[:-k]
        for p in (np.asarray(e.steps[:, features.POS], np.float64) for e in episodes)
        for k in range(1, min(chunk_size, len(p) - 1) + 1)
    ]
    if not offsets:
        raise DatasetError("relative positions: no episode has two steps")
    fitted = Normalizer.fit(offsets)
    m, s = action.mean.copy(), action.std.copy()
    m[features.POS], s[features.POS] = fitted.mean, fitted.std
    return Normalizer(m, s)


class ChunkDataset(torch.utils.data.Dataset[dict[str, torch.Tensor]]):
    """(observation, action chunk) samples, one per (episode, step t < T-1, image variant),
    normalised. An episode with robot-line variants gives two samples per step (its images as
    recorded and as deployment draws them); ``robot_line=False`` uses the recorded ones only.
    ``action_position="relative"``: the chunk's TCP positions are offsets from the step's own
    (learning.features.relative_positions), normalised by their own statistics (``stats`` then
    holds them; a checkpoint saves these).

    Each item: images (V, 3, H, W) float32 in [0, 1] at ``image_hw``; state (16,), actions
    (chunk, 16), is_pad (chunk,) bool, action_valid (16,) bool, intrinsics (V, 4) float32
    (``self.intrinsics``). Missing dims are 0 after normalisation (and masked out of the loss).

    ``cache_bytes``: when every frame, decoded and resized to ``image_hw`` (uint8), fits in
    this many bytes, all are decoded once here and items read them from memory (``cached``);
    otherwise each item decodes its JPEGs (then read items in DataLoader workers).
    """

    def __init__(
        self,
        root: Path,
        chunk_size: int,
        image_hw: tuple[int, int],
        stats: DatasetStats | None = None,
        robot_line: bool = True,
        action_position: str = "absolute",
        cache_bytes: int = 0,
    ) -> None:
        if action_position not in features.ACTION_POSITIONS:
            raise DatasetError(
                f"unknown action position {action_position!r}; "
                f"valid: {', '.join(features.ACTION_POSITIONS)}"
            )
        self.root = Path(root)
        self.manifest = read_manifest(self.root)
        self.chunk_size = chunk_size
        self.image_hw = image_hw
        self.action_position = action_position
        #: The image streams, in the order items stack them.
        self.views = tuple(str(v) for v in self.manifest["views"])
        self.episodes = [load_episode(self.root, e["id"], self.views)
                         for e in self.manifest["episodes"]]  # fmt: skip
        if stats is None:
            stats = read_stats(self.root)
            if action_position == "relative":
                rel = relative_position_normalizer(stats.action, self.episodes, chunk_size)
                stats = DatasetStats(stats.state, rel)
        self.stats = stats
        #: Per episode, each view's normalised intrinsics (Episode.view_intrinsics), (V, 4);
        #: NaN where the manifest has none (datasets processed before they were recorded).
        self.intrinsics = [
            np.array([e.get("view_intrinsics", {}).get(v, [np.nan] * 4) for v in self.views],
                     np.float32)
            for e in self.manifest["episodes"]
        ]  # fmt: skip
        self.index = [
            (i, t, variant)
            for i, e in enumerate(self.episodes)
            for variant in ((False, True) if robot_line and e.has_alt else (False,))
            for t in range(len(e.steps) - 1)
        ]
        h, w = image_hw
        need = sum(len(off) - 1 for e in self.episodes for _, off in e.jpeg.values()) * h * w * 3
        #: Decoded frames by episode and view, (T, H, W, 3) uint8, when they fit the budget.
        self.frames: list[dict[str, NDArray[np.uint8]]] | None = None
        if need <= cache_bytes:
            self.frames = [
                {
                    v: np.stack([self.decode(e, v, t) for t in range(len(off) - 1)])
                    for v, (_, off) in e.jpeg.items()
                }
                for e in self.episodes
            ]

    @property
    def cached(self) -> bool:
        """Whether every frame is held decoded in memory (see the class docstring)."""
        return self.frames is not None

    @property
    def rate_hz(self) -> float:
        return float(self.manifest["rate_hz"])

    @property
    def stored_hw(self) -> tuple[int, int]:
        """Size the processed images are stored at (H, W) [px]."""
        h, w = self.manifest["image_hw"]
        return int(h), int(w)

    @property
    def start_q(self) -> tuple[float, ...] | None:
        """A typical start configuration [rad]: the episode start closest to all others (a mean
        of configurations on different IK branches would be on none); None without joints."""
        firsts = [
            e.steps[0, features.Q]
            for e in self.episodes
            if e.step_valid[features.Q].all() and e.t_s[0] == 0.0
        ]  # recording starts only
        if not firsts:
            return None
        q = np.asarray(firsts, np.float64)
        spread = np.abs(q[:, None] - q[None]).max(-1).sum(1)
        return tuple(q[int(np.argmin(spread))].tolist())

    @property
    def start_pose(self) -> NDArray[np.float64] | None:
        """A typical start TCP pose in the dataset's pose frame (4x4): the recording start
        nearest all others in position (a policy without joint data starts there, by IK at
        deployment); None without valid start poses."""
        starts = [
            features.pose_from_vector(e.steps[0])
            for e in self.episodes
            if e.step_valid[features.POS].all() and e.step_valid[features.ROT].all()
            and e.t_s[0] == 0.0
        ]  # fmt: skip
        if not starts:
            return None
        p = np.asarray([T[:3, 3] for T in starts])
        spread = np.linalg.norm(p[:, None] - p[None], axis=-1).sum(1)
        return np.asarray(starts[int(np.argmin(spread))], np.float64)

    @property
    def T_base_cam(self) -> NDArray[np.float64] | None:
        """The external camera's pose in the robot base frame (4x4) the recordings were made
        with: the episode's closest to all others (deployment checks its own camera against it);
        None when the manifest has none."""
        poses = [
            np.asarray(e["T_base_cam"]) for e in self.manifest["episodes"] if e.get("T_base_cam")
        ]
        if not poses:
            return None
        p = np.stack([T[:3, 3] for T in poses])
        spread = np.linalg.norm(p[:, None] - p[None], axis=-1).sum(1)
        return np.asarray(poses[int(np.argmin(spread))], np.float64)

    @property
    def view_poses(self) -> dict[str, NDArray[np.float64]]:
        """Each view's camera pose in the robot base frame (4x4) during the recordings: the
        episode's closest to all others, per view (deployment checks its cameras against them;
        the egocentric view: the head's optical frame); views without a recorded pose are
        absent (datasets written before view poses: ``ext`` from ``T_base_cam``)."""
        out = {}
        for v in self.views:
            poses = [np.asarray(e["view_poses"][v]) for e in self.manifest["episodes"]
                     if v in e.get("view_poses", {})]  # fmt: skip
            if poses:
                p = np.stack([T[:3, 3] for T in poses])
                spread = np.linalg.norm(p[:, None] - p[None], axis=-1).sum(1)
                out[v] = np.asarray(poses[int(np.argmin(spread))], np.float64)
        cam = self.T_base_cam
        if "ext" in self.views and "ext" not in out and cam is not None:
            out["ext"] = cam
        return out

    @property
    def pose_frame(self) -> str:
        """Frame of the TCP poses in the step vectors (datasets written before it was recorded
        are in the base frame)."""
        return features.check_pose_frame(str(self.manifest.get("pose_frame", "base")))

    @property
    def gripper_feature(self) -> str:
        """What the gripper entry holds: ``command`` (binary) or, in datasets written before it
        was recorded, ``opening``."""
        return str(self.manifest.get("gripper", "opening"))

    @property
    def joint_actions(self) -> bool:
        """Whether any episode has joint actions (else the policy commands poses through IK)."""
        return any(bool(e.step_valid[features.Q].all()) for e in self.episodes)

    def __len__(self) -> int:
        return len(self.index)

    def decode(self, ep: LoadedEpisode, view: str, t: int) -> NDArray[np.uint8]:
        """Frame t of ``view``, decoded and resized to ``image_hw``: (H, W, 3) uint8 RGB."""
        return resize_for_model(decode_jpeg(*ep.jpeg[view], t), self.image_hw)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        i, t, variant = self.index[k]
        ep = self.episodes[i]
        views = [alt_view(v) if variant else v for v in self.views]
        if self.frames is None:
            imgs = np.stack([self.decode(ep, v, t) for v in views])
        else:
            imgs = np.stack([self.frames[i][v][t] for v in views])
        actions, is_pad = chunk_at(ep.steps, t, self.chunk_size)
        if self.action_position == "relative":
            actions = features.relative_positions(actions, ep.steps[t])
        valid = ep.step_valid
        state = np.where(valid, self.stats.state.normalize(ep.steps[t]), 0.0)
        actions = np.where(valid, self.stats.action.normalize(actions), 0.0)
        return {
            "images": torch.from_numpy(imgs).permute(0, 3, 1, 2).float().div_(255.0),
            "state": torch.from_numpy(state).float(),
            "actions": torch.from_numpy(actions).float(),
            "is_pad": torch.from_numpy(is_pad),
            "action_valid": torch.from_numpy(valid.copy()),
            "intrinsics": torch.from_numpy(self.intrinsics[i]),
        }
