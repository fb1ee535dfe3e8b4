"""An aligned recording -> processed episodes for the dataset: one per segment of consecutive grid
steps (``AlignedEpisode.segments``: split at pauses and missed grid steps), further split at IK
solution switches. Observation/action chunks are cut within one processed episode, so none reaches
across a pause or a missed step."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import View
from core.robot import QD_MAX
from learning import features
from learning.dataset import VIEWS, DatasetError, Episode, alt_view
from learning.processing.frame import ProcessedImage, Scene, process_image_variants
from learning.processing.masks import Segmenter
from learning.processing.views import T_HEAD_OPTICAL, ego_view, view_from_intrinsics
from sessions.align import AlignedEpisode

FloatArray = NDArray[np.float64]

#: A step faster than this multiple of the joint speed limits is a solution switch, not motion.
JUMP_FACTOR = 1.5

#: Modalities whose images show a human arm (virtual robot only in the headset) vs a real robot.
HUMAN_MODALITIES = ("robot", "hand")


def actor_of(modality: str) -> str:
    return "human" if modality in HUMAN_MODALITIES else "robot"


def _tcp_poses(ep: AlignedEpisode) -> FloatArray:
    """T_base_tcp per step; for hand-only recordings from the wrist and the hand->TCP offset."""
    T = ep.T_base_tcp
    if np.all(np.isfinite(T)):
        return T
    if not np.all(np.isfinite(ep.T_world_wrist)):
        raise DatasetError(f"episode {ep.id}: neither TCP nor wrist poses are complete")
    T_base_world = np.linalg.inv(ep.T_world_base)
    return np.einsum("nij,njk->nik", T_base_world, ep.T_world_wrist) @ ep.calibration.T_wrist_tcp


def step_vectors(
    ep: AlignedEpisode, pose_frame: str = "camera"
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """(N, 16) observation/action vectors of every step and which dims the episode has; TCP
    poses in ``pose_frame`` (``camera``: the external camera's optical frame, ``base``: the
    robot base frame; see learning.features)."""
    has_q = bool(np.all(np.isfinite(ep.q)))
    if ep.modality != "hand" and not has_q:
        raise DatasetError(f"episode {ep.id} ({ep.modality}): joint angles missing or NaN")
    if not np.all(np.isfinite(ep.gripper)):
        raise DatasetError(f"episode {ep.id}: gripper stream missing or NaN")
    T = _tcp_poses(ep)
    if features.check_pose_frame(pose_frame) == "camera":
        if ep.T_world_cam is None or not np.all(np.isfinite(ep.T_world_cam)):
            raise DatasetError(
                f"episode {ep.id}: no external camera calibration for pose frame 'camera'"
            )
        # per step: the base may be re-calibrated within a recording
        T_cam_base = np.einsum("ij,njk->nik", np.linalg.inv(ep.T_world_cam), ep.T_world_base)
        T = T_cam_base @ T
    # the binary command (1 open, 0 closed): see learning.features
    grip = np.where(np.asarray(ep.gripper_closed, bool), 0.0, 1.0)
    vecs = np.stack(
        [features.step_vector(ep.q[i] if has_q else None, T[i], grip[i]) for i in range(ep.n_steps)]
    )
    valid = features.VALID_WITH_JOINTS if has_q else features.VALID_POSE_ONLY
    return vecs, valid.copy()


def split_at_jumps(
    segments: list[tuple[int, int]], q: FloatArray, t_s: FloatArray
) -> list[tuple[int, int]]:
    """Split [start, stop) segments where q jumps faster than JUMP_FACTOR x the UR3e's speed
    limits (an IK solution switch: the virtual robot changed branch, no robot can follow).
    q (N, 6) [rad], NaN for hand-only episodes (never split); t_s (N,) [s]."""
    if not np.all(np.isfinite(q)):
        return segments
    dt = np.maximum(np.diff(t_s), 1e-3)
    fast = np.any(np.abs(np.diff(q, axis=0)) > JUMP_FACTOR * QD_MAX * dt[:, None], axis=1)
    cuts = set((np.flatnonzero(fast) + 1).tolist())
    out = []
    for a, b in segments:
        edges = [a, *sorted(c for c in cuts if a < c < b), b]
        out += list(itertools.pairwise(edges))
    return out


def _scene(ep: AlignedEpisode, i: int) -> Scene:
    q = ep.q[i] if np.all(np.isfinite(ep.q[i])) else None
    hand = ep.hand_joints[i] if np.isfinite(ep.hand_joints[i, 0]).all() else None
    return Scene(
        ep.T_world_base[i],
        ep.calibration.T_tool0_tcp,
        q,
        hand,
        ep.T_world_head[i],
        ep.T_world_wrist[i],
        actor_of(ep.modality),
    )


@dataclass(frozen=True)
class ViewSource:
    """One view's raw images of an episode: images (N, H, W, 3) RGB; view_at(i): the camera
    model at step i (a fixed camera's, or the headset's at that step's head pose); depth_m
    (N, H, W) [m] or None."""

    images: NDArray[np.uint8]
    view_at: Callable[[int], View]
    depth_m: FloatArray | None


def view_source(ep: AlignedEpisode, name: str) -> ViewSource:
    """The images and camera model of view ``name`` (``AlignedEpisode.views``); DatasetError
    names a missing view or a camera whose intrinsics or pose the recording lacks."""
    if name not in ep.views:
        raise DatasetError(f"episode {ep.id}: missing image stream(s) [{name!r}]; it has "
                           f"{ep.views}")  # fmt: skip
    if name == "ego":
        assert ep.ego_color is not None
        hw = ep.ego_color.shape[1:3]
        return ViewSource(ep.ego_color, lambda i: ego_view(ep.T_world_head[i]).resized(hw), None)
    if name == "ext":
        assert ep.ext_color is not None
        if ep.intrinsics is None or ep.T_world_cam is None:
            raise DatasetError(f"episode {ep.id}: no external camera calibration")
        ext = view_from_intrinsics(ep.intrinsics, ep.T_world_cam)
        depth = None if ep.depth is None else ep.depth.astype(np.float64) * ep.depth_scale
        return ViewSource(ep.ext_color, lambda i: ext, depth)
    cam = ep.cameras[name]
    if cam.intrinsics is None or cam.T_world_cam is None:
        lacks = [n for n, v in (("intrinsics", cam.intrinsics), ("pose", cam.T_world_cam))
                 if v is None]  # fmt: skip
        raise DatasetError(f"episode {ep.id}: camera {name!r} has no {' or '.join(lacks)} "
                           "(calibrate it: armimic calibrate camera --camera NAME)")  # fmt: skip
    fixed = view_from_intrinsics(cam.intrinsics, cam.T_world_cam)
    depth = (None if cam.depth is None or cam.depth_scale is None
             else cam.depth.astype(np.float64) * cam.depth_scale)  # fmt: skip
    return ViewSource(cam.color, lambda i: fixed, depth)


def normalized_intrinsics(view: View) -> tuple[float, float, float, float]:
    """(fx/W, fy/H, cx/W, cy/H) of ``view``: its pinhole model at any resize of its image."""
    h, w = view.hw
    K = view.K
    return (float(K[0, 0] / w), float(K[1, 1] / h), float(K[0, 2] / w), float(K[1, 2] / h))


def view_pose(ep: AlignedEpisode, name: str) -> FloatArray | None:
    """Where view ``name``'s camera was in the robot base frame at the episode's first step
    (4x4 [m]; the egocentric view: the head's optical frame), None when unknown."""
    if name == "ego":
        T_world = ep.T_world_head[0] @ T_HEAD_OPTICAL
    elif name == "ext":
        T_world = ep.T_world_cam
    else:
        T_world = ep.cameras[name].T_world_cam if name in ep.cameras else None
    if T_world is None:
        return None
    T = np.linalg.inv(ep.T_world_base[0]) @ T_world
    return T if np.all(np.isfinite(T)) else None


def process_episode(
    ep: AlignedEpisode,
    out_hw: tuple[int, int],
    segmenter: Segmenter | None = None,
    preview: Path | None = None,
    pose_frame: str = "camera",
    views: Sequence[str] = VIEWS,
) -> list[Episode]:
    """Masked, red-lined images of ``views`` (``AlignedEpisode.views`` names) and step vectors
    (TCP poses in ``pose_frame``), one episode per segment (see the module docstring) of at
    least 2 steps; ``preview`` gets PNGs."""
    missing = [v for v in views if v not in ep.views]
    if missing:
        raise DatasetError(f"episode {ep.id}: missing image stream(s) {missing}; it has "
                           f"{ep.views}")  # fmt: skip
    sources = {v: view_source(ep, v) for v in views}
    vecs, valid = step_vectors(ep, pose_frame)
    actor = actor_of(ep.modality)
    # Recordings with the virtual robot are also drawn as a deployment image is (red line along
    # the robot): the robot-line variant the training mixes in (see learning.dataset).
    alt = actor == "human" and bool(np.all(np.isfinite(ep.q)))
    actors = (actor, "robot") if alt else (actor,)
    keys = (*views, *(alt_view(v) for v in views)) if alt else tuple(views)
    images: dict[str, list[NDArray[np.uint8]]] = {k: [] for k in keys}
    for i in range(ep.n_steps):
        scene = _scene(ep, i)
        done: dict[str, ProcessedImage] = {}
        for v, src in sources.items():
            depth = None if src.depth_m is None else src.depth_m[i]
            out = process_image_variants(src.images[i], src.view_at(i), scene, out_hw, depth,
                                         segmenter, actors)  # fmt: skip
            images[v].append(out[actor].image)
            if alt:
                images[alt_view(v)].append(out["robot"].image)
            done[v] = out[actor]
        if preview is not None and i % 10 == 0:
            write_preview(preview / f"{ep.id}_{i:04d}.png", ep, i, sources, done, out_hw)
    T_base_cam = view_pose(ep, "ext")
    poses = {v: T for v in views if (T := view_pose(ep, v)) is not None}
    intrinsics = {v: normalized_intrinsics(src.view_at(0)) for v, src in sources.items()}
    out_eps = []
    for k, (a, b) in enumerate(split_at_jumps(ep.segments, ep.q, ep.t_s)):
        if b - a < 2:
            continue
        out_eps.append(
            Episode(
                f"{ep.id}_s{k}",
                ep.task,
                ep.modality,
                ep.t_s[a:b],
                vecs[a:b],
                valid,
                {v: np.stack(images[v][a:b]) for v in images},
                T_base_cam,
                views=tuple(views),
                view_poses=poses,
                view_intrinsics=intrinsics,
            )
        )
    return out_eps


def write_preview(path: Path, ep: AlignedEpisode, i: int, sources: dict[str, ViewSource],
                  done: dict[str, ProcessedImage], out_hw: tuple[int, int]) -> None:  # fmt: skip
    """One PNG: raw | processed for each view, masks tinted (robot blue, hand green)."""
    h, w = out_hw
    rows = []
    for v, p in done.items():
        r = cv2.resize(sources[v].images[i], (w, h), interpolation=cv2.INTER_AREA)
        tint = r.copy()
        tint[p.robot_mask] = (0.5 * tint[p.robot_mask] + (0, 0, 127)).astype(np.uint8)
        tint[p.hand_mask] = (0.5 * tint[p.hand_mask] + (0, 127, 0)).astype(np.uint8)
        rows.append(np.concatenate([r, tint, p.image], axis=1))
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(rows, axis=0), cv2.COLOR_RGB2BGR))
