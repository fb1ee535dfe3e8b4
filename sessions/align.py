"""Aligned episode reader: per-step arrays on the recording grid.

The grid is the episode's ``/armimic/sample`` times (10 Hz by default, none while paused). Each
stream is brought onto it from its own timestamps: images by nearest in time, poses by SLERP (and
linear translation) between the stream samples around the grid time, joints/hand joints linearly,
gripper by the latest value. A grid step whose nearest stream data is farther than the tolerance is
reported in ``gaps`` (the value is still filled with the nearest data, never invented).

Missed grid steps: the live loop's grid starts at the episode start and again at each resume, and a
late sample fills the step it falls in (``sessions.live``); a step that got no sample is reported as
a ``grid`` gap and splits ``segments`` as a pause does, so nothing bridges it.
Frames: ``world`` (fixed at session start), ``base`` (robot base), ``cam_ext`` (external camera),
``cam_<name>`` (further cameras, ``AlignedEpisode.cameras``).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.reader import make_reader
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation, Slerp

from hal.types import CameraIntrinsics, FloatArray
from sessions import schema
from sessions.episode import Calibration, EpisodeMeta, Summary
from sessions.errors import AlignmentError
from sessions.mcapfile import iter_decoded, read_header


@dataclass(frozen=True)
class AlignConfig:
    """Tolerances [s]: the farthest a stream's nearest sample may be from a grid step before the
    step is reported as a gap. images: decode images (False: only poses/joints, much faster).

    For previews (thumbnails): image_stride keeps images of every image_stride-th grid step only
    (``AlignedEpisode.image_steps`` says which); max_size [px] bounds the longer image side,
    colour decoded at a reduced JPEG scale and depth subsampled (nearest, so every value is a
    measured one). Intrinsics stay those of the full-size images.
    """

    image_tolerance_s: float = 0.15
    pose_tolerance_s: float = 0.15
    joint_tolerance_s: float = 0.15
    images: bool = True
    image_stride: int = 1
    max_size: int | None = None

    def __post_init__(self) -> None:
        if int(self.image_stride) != self.image_stride or self.image_stride < 1:
            raise ValueError(f"AlignConfig.image_stride must be an integer >= 1, got "
                             f"{self.image_stride}")  # fmt: skip
        if self.max_size is not None and (int(self.max_size) != self.max_size
                                          or self.max_size < 8):  # fmt: skip
            raise ValueError(f"AlignConfig.max_size must be None or an integer >= 8 [px], got "
                             f"{self.max_size}")  # fmt: skip


GRID = "grid"


@dataclass(frozen=True)
class Gap:
    """Steps [start, stop) where ``stream`` had no data within tolerance; worst_s: the largest
    distance [s]. For ``stream == GRID``: ``missed`` grid steps got no sample between steps
    start - 1 and start (start == stop: they have no rows); worst_s: the time between those two
    samples [s]."""

    stream: str
    start: int
    stop: int
    worst_s: float
    missed: int = 0


@dataclass(frozen=True)
class CameraStream:
    """A further camera's images on the grid: color (N, H, W, 3) uint8 RGB; depth (N, H, W)
    uint16 (metres = value * depth_scale) or None; intrinsics [px] or None when the camera gave
    none; T_world_cam: its optical frame in world (4x4 [m]) or None when unknown."""

    color: NDArray[np.uint8]
    depth: NDArray[np.uint16] | None
    intrinsics: CameraIntrinsics | None
    depth_scale: float | None
    T_world_cam: FloatArray | None


@dataclass
class AlignedEpisode:
    """An episode on its recording grid (N steps). Arrays are NaN (float) where a stream is absent
    (e.g. ``q`` of a ``hand`` episode). Images RGB uint8; depth uint16 (metres = value·depth_scale).

    t_ns (N,) grid times [ns, session monotonic]; q (N,6) [rad]; T_base_tcp, T_world_head,
    T_world_wrist, T_world_base (N,4,4) [m]; hand_joints (N,25,3) [m] in world; gripper (N,) opening
    in [0,1]; gripper_closed (N,) bool; segments: [start, stop) runs of steps without a pause or
    missed grid step between them (action chunks must not cross them); pauses: [(start_s,
    end_s, reason)] relative to the first step; image_steps: the grid step of each image row
    (all N steps unless ``AlignConfig.image_stride`` > 1).
    """

    meta: EpisodeMeta
    calibration: Calibration
    summary: Summary | None
    t_ns: NDArray[np.int64]
    state: list[str]
    q: FloatArray
    T_base_tcp: FloatArray
    T_world_head: FloatArray
    T_world_wrist: FloatArray
    T_world_base: FloatArray
    hand_joints: FloatArray
    gripper: FloatArray
    gripper_closed: NDArray[np.bool_]
    ext_color: NDArray[np.uint8] | None
    ego_color: NDArray[np.uint8] | None
    depth: NDArray[np.uint16] | None
    segments: list[tuple[int, int]]
    pauses: list[tuple[float, float, str]]
    gaps: list[Gap] = field(default_factory=list)
    image_steps: NDArray[np.intp] | None = None
    cameras: dict[str, CameraStream] = field(default_factory=dict)

    @property
    def views(self) -> list[str]:
        """The image streams this episode holds, by view name: ``ext`` (the primary camera),
        ``ego`` (the headset), then each further camera by its name."""
        own = [v for v, img in (("ext", self.ext_color), ("ego", self.ego_color))
               if img is not None]  # fmt: skip
        return [*own, *self.cameras]

    @property
    def id(self) -> str:
        return self.meta.id

    @property
    def task(self) -> str:
        return self.meta.task

    @property
    def modality(self) -> str:
        return self.meta.modality

    @property
    def n_steps(self) -> int:
        return len(self.t_ns)

    @property
    def t_s(self) -> FloatArray:
        """Step times [s] from the first step."""
        return (self.t_ns - self.t_ns[0]) / 1e9 if len(self.t_ns) else np.zeros(0)

    @property
    def T_world_tcp(self) -> FloatArray:
        return np.einsum("nij,njk->nik", self.T_world_base, self.T_base_tcp)

    @property
    def T_world_cam(self) -> FloatArray | None:
        return self.calibration.T_world_cam

    @property
    def intrinsics(self) -> CameraIntrinsics | None:
        return self.calibration.intrinsics

    @property
    def depth_scale(self) -> float:
        return self.calibration.depth_scale


class _Stream:
    """Time-sorted samples of one stream."""

    def __init__(self) -> None:
        self.t: list[int] = []
        self.v: list[Any] = []

    def add(self, t_ns: int, value: Any) -> None:
        self.t.append(int(t_ns))
        self.v.append(value)

    def sorted(self) -> tuple[NDArray[np.int64], list[Any]]:
        order = np.argsort(np.asarray(self.t, dtype=np.int64), kind="stable")
        return np.asarray(self.t, dtype=np.int64)[order], [self.v[i] for i in order]


def _nearest(ts: NDArray[np.int64], grid: NDArray[np.int64]) -> tuple[NDArray[np.intp], FloatArray]:
    """Index of the nearest sample for each grid time, and its distance [s]."""
    hi = np.clip(np.searchsorted(ts, grid), 0, len(ts) - 1)
    lo = np.clip(hi - 1, 0, len(ts) - 1)
    pick = np.where(np.abs(ts[lo] - grid) <= np.abs(ts[hi] - grid), lo, hi)
    return pick, np.abs(ts[pick] - grid) / 1e9


def _bracket(ts: NDArray[np.int64], grid: NDArray[np.int64]) -> tuple[Any, Any, FloatArray]:
    """Indices around each grid time and the interpolation weight (clamped to [0, 1])."""
    hi = np.clip(np.searchsorted(ts, grid, side="right"), 1, len(ts) - 1)
    lo = hi - 1
    span = (ts[hi] - ts[lo]).astype(np.float64)
    w = np.where(span > 0, (grid - ts[lo]) / np.where(span > 0, span, 1.0), 0.0)
    return lo, hi, np.clip(w, 0.0, 1.0)


def _interp_poses(ts: NDArray[np.int64], T: FloatArray, grid: NDArray[np.int64]) -> FloatArray:
    if len(ts) == 1:
        return np.repeat(T[:1], len(grid), axis=0)
    out = np.repeat(np.eye(4)[None], len(grid), axis=0)
    clamped = np.clip(grid, ts[0], ts[-1])
    # Slerp needs strictly increasing times: keep the last of equal stamps.
    keep = np.append(np.diff(ts) > 0, True)
    ts_u, T_u = ts[keep], T[keep]
    if len(ts_u) == 1:
        return np.repeat(T_u[:1], len(grid), axis=0)
    out[:, :3, :3] = Slerp(ts_u.astype(np.float64), Rotation.from_matrix(T_u[:, :3, :3]))(
        clamped.astype(np.float64)
    ).as_matrix()
    for k in range(3):
        out[:, k, 3] = np.interp(clamped, ts_u, T_u[:, k, 3])
    return out


def _interp_linear(ts: NDArray[np.int64], v: FloatArray, grid: NDArray[np.int64]) -> FloatArray:
    if len(ts) == 1:
        return np.repeat(v[:1], len(grid), axis=0)
    lo, hi, w = _bracket(ts, grid)
    shape = (-1,) + (1,) * (v.ndim - 1)
    return v[lo] * (1.0 - w.reshape(shape)) + v[hi] * w.reshape(shape)


def _grid_steps(grid: NDArray[np.int64], t0_ns: int, resumes: list[int],
                rate_hz: float) -> tuple[NDArray[np.intp], NDArray[np.int64]]:  # fmt: skip
    """For each sample (times ``grid`` [ns]): the run it belongs to (runs start at the episode
    start ``t0_ns`` and at each resume [ns]) and the grid step it fills within its run, counted
    as ``sessions.live`` does (period ``int(1e9 / rate_hz)`` [ns], a late sample fills the step
    it falls in)."""
    period = int(1e9 / rate_hz)
    anchors = np.unique(np.asarray([min(t0_ns, int(grid[0])), *resumes], dtype=np.int64))
    run = np.clip(np.searchsorted(anchors, grid, side="right") - 1, 0, len(anchors) - 1)
    return run, (grid - anchors[run]) // period


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) runs where mask is True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(),
                    strict=True))  # fmt: skip


_REDUCED = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
            8: cv2.IMREAD_REDUCED_COLOR_8}  # fmt: skip


class _JpegDecoder:
    """RGB from JPEG, at most max_size [px] on the longer side. The JPEG itself decodes at 1/2,
    1/4 or 1/8 scale (much cheaper than decoding in full and shrinking), chosen from the first
    image's size: a stream keeps one size."""

    def __init__(self, max_size: int | None) -> None:
        self.max_size = max_size
        self._factor: int | None = None if max_size else 1

    def __call__(self, msg: Any) -> NDArray[np.uint8]:
        buf = np.frombuffer(msg.data, np.uint8)
        img = cv2.imdecode(buf, _REDUCED[self._factor or 1])
        if img is None:
            raise AlignmentError("an image in the episode is not a decodable JPEG")
        if self.max_size:
            if self._factor is None:
                long = max(img.shape[:2])
                self._factor = max([f for f in _REDUCED if long / f >= self.max_size] or [1])
                if self._factor > 1:
                    return self(msg)
            long = max(img.shape[:2])
            if long > self.max_size:
                s = self.max_size / long
                size = (max(1, round(img.shape[1] * s)), max(1, round(img.shape[0] * s)))
                img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2RGB), dtype=np.uint8)


def _depth_decoder(max_size: int | None) -> Any:
    def decode(msg: Any) -> NDArray[np.uint16]:
        try:
            d = schema.depth_array(msg)
        except ValueError as exc:
            raise AlignmentError(f"an episode depth image: {exc}") from exc
        k = 1 if not max_size else -(-max(d.shape) // max_size)
        return d[::k, ::k].astype(np.uint16)

    return decode


def _topics(path: str | Path) -> set[str]:
    """The topics of an episode file's channels (from its summary: nothing is decoded)."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception as exc:  # mcap raises its own errors on a damaged summary
        raise AlignmentError(f"{path}: cannot read the file's channel list: {exc}") from exc
    return set() if summary is None else {c.topic for c in summary.channels.values()}


def camera_names(path: str | Path) -> list[str]:
    """The further cameras an episode file records (``/cam/<name>/color`` channels), sorted."""
    parts = (schema.cam_topic_parts(t) for t in _topics(path))
    return sorted({p[0] for p in parts if p is not None and p[1] == "color"})


def episode_views(path: str | Path) -> list[str]:
    """The image streams of an episode file by view name, as ``AlignedEpisode.views`` lists
    them, without decoding it."""
    topics = _topics(path)
    own = [v for v, t in (("ext", schema.EXT_COLOR), ("ego", schema.EGO_COLOR)) if t in topics]
    parts = (schema.cam_topic_parts(t) for t in topics)
    return [*own, *sorted({p[0] for p in parts if p is not None and p[1] == "color"})]


def read_aligned(path: str | Path, config: AlignConfig | None = None) -> AlignedEpisode:
    """Read an episode file onto its recording grid (see the module docstring)."""
    cfg = config or AlignConfig()
    path = Path(path)
    header = read_header(path)
    topics = set(schema.JSON_TOPICS) | set(schema.POSE_TOPICS)
    names = camera_names(path) if cfg.images else []
    if cfg.images:  # the foxglove views (scenes, cloud, log) are for viewers: not decoded here
        topics |= {schema.EXT_COLOR, schema.EGO_COLOR, schema.EXT_DEPTH}
        topics |= {schema.cam_topic(n, s) for n in names for s in schema.CAM_STREAMS}
    streams: dict[str, _Stream] = {}
    grid_t: list[int] = []
    states: list[str] = []
    for m in iter_decoded(path, topics):
        if m.topic == schema.SAMPLE:
            grid_t.append(m.log_time_ns)
            states.append(str(m.data.get("state", "")))
        elif m.topic not in (schema.PAUSE, schema.EVENTS, schema.FEASIBILITY, schema.CONTROLLER):
            streams.setdefault(m.topic, _Stream()).add(m.publish_time_ns, m.data)
    if not grid_t:
        raise AlignmentError(f"{path}: the episode has no samples")
    grid = np.asarray(grid_t, dtype=np.int64)
    n = len(grid)
    gaps: list[Gap] = []

    def note_gaps(name: str, dist: FloatArray, tol: float) -> None:
        for a, b in _runs(dist > tol):
            gaps.append(Gap(name, a, b, float(dist[a:b].max())))

    def pose_stream(name: str) -> FloatArray:
        topic = schema.POSES[name][0]
        if topic not in streams:
            return np.full((n, 4, 4), np.nan)
        ts, vals = streams[topic].sorted()
        T = np.stack([schema.frame_transform_pose(v) for v in vals])
        note_gaps(name, _nearest(ts, grid)[1], cfg.pose_tolerance_s)
        return _interp_poses(ts, T, grid)

    def linear_stream(topic: str, name: str, get: Any, shape: tuple[int, ...]) -> FloatArray:
        if topic not in streams:
            return np.full((n, *shape), np.nan)
        ts, vals = streams[topic].sorted()
        v = np.stack([np.asarray(get(x), dtype=np.float64).reshape(shape) for x in vals])
        note_gaps(name, _nearest(ts, grid)[1], cfg.joint_tolerance_s)
        return _interp_linear(ts, v, grid)

    steps = np.arange(0, n, int(cfg.image_stride))

    def image_stream(topic: str, name: str, decode: Any) -> NDArray[Any] | None:
        if topic not in streams:
            return None
        ts, vals = streams[topic].sorted()
        pick, dist = _nearest(ts, grid)
        note_gaps(name, dist, cfg.image_tolerance_s)
        pick = pick[steps]
        cache: dict[int, NDArray[Any]] = {}
        for i in np.unique(pick):
            cache[int(i)] = decode(vals[int(i)])
        return np.stack([cache[int(i)] for i in pick])

    def camera_stream(name: str) -> CameraStream | None:
        color = image_stream(schema.cam_topic(name, "color"), f"{name}_color",
                             _JpegDecoder(cfg.max_size))  # fmt: skip
        if color is None:
            return None
        depth = image_stream(schema.cam_topic(name, "depth"), f"{name}_depth",
                             _depth_decoder(cfg.max_size))  # fmt: skip
        first = {st: streams[schema.cam_topic(name, st)].sorted()[1][0]
                 for st in ("calibration", "pose", "info")
                 if schema.cam_topic(name, st) in streams}  # fmt: skip
        k = None if "calibration" not in first else _intrinsics(first["calibration"])
        pose = None if "pose" not in first else schema.frame_transform_pose(first["pose"])
        info = first.get("info", {})
        scale = info.get("depth_scale")
        return CameraStream(color, depth, k, None if scale is None else float(scale), pose)

    cameras = {n: c for n in names if (c := camera_stream(n)) is not None}
    q = linear_stream(schema.JOINT_STATE, "joints", lambda d: d["position"], (6,))
    hand = linear_stream(schema.HAND_JOINTS, "hand",
                         lambda d: [[np.nan if v is None else v for v in row]
                                    for row in d["positions"]], (25, 3))  # fmt: skip
    if schema.GRIPPER in streams:
        ts, vals = streams[schema.GRIPPER].sorted()
        prev = np.clip(np.searchsorted(ts, grid, side="right") - 1, 0, len(ts) - 1)
        gripper = np.array([float(vals[i]["opening"]) for i in prev])
        closed = np.array([bool(vals[i]["closed"]) for i in prev])
        note_gaps("gripper", _nearest(ts, grid)[1], cfg.joint_tolerance_s)
    else:
        gripper, closed = np.full(n, np.nan), np.zeros(n, dtype=bool)
    base = pose_stream("base")
    if np.isnan(base).all():
        base = np.repeat(header.calibration.T_world_base[None], n, axis=0)

    summary = header.summary
    spans = summary.pauses if summary else []
    run, step = _grid_steps(grid, header.meta.t0_ns, [b for _, b, _ in spans], header.meta.rate_hz)
    missed = np.where(np.diff(run) == 0, np.diff(step) - 1, 0)
    for i in np.flatnonzero(missed > 0) + 1:
        gaps.append(Gap(GRID, int(i), int(i), float(grid[i] - grid[i - 1]) / 1e9,
                        int(missed[i - 1])))  # fmt: skip
    breaks = np.flatnonzero((np.diff(run) != 0) | (missed > 0)) + 1
    bounds = [0, *breaks.tolist(), n]
    t0 = grid[0]
    pauses = [(float(a - t0) / 1e9, float(b - t0) / 1e9, r) for a, b, r in spans]
    return AlignedEpisode(
        meta=header.meta, calibration=header.calibration, summary=summary, t_ns=grid,
        state=states, q=q, T_base_tcp=pose_stream("tcp"), T_world_head=pose_stream("head"),
        T_world_wrist=pose_stream("wrist"), T_world_base=base, hand_joints=hand,
        gripper=gripper, gripper_closed=closed,
        ext_color=image_stream(schema.EXT_COLOR, "ext_color", _JpegDecoder(cfg.max_size)),
        ego_color=image_stream(schema.EGO_COLOR, "ego_color", _JpegDecoder(cfg.max_size)),
        depth=image_stream(schema.EXT_DEPTH, "depth", _depth_decoder(cfg.max_size)),
        segments=list(itertools.pairwise(bounds)), pauses=pauses, gaps=gaps, image_steps=steps,
        cameras=cameras,
    )  # fmt: skip


def _intrinsics(msg: Any) -> CameraIntrinsics:
    """The pinhole model of a foxglove CameraCalibration message."""
    K = list(msg.K)
    return CameraIntrinsics(int(msg.width), int(msg.height), float(K[0]), float(K[4]),
                            float(K[2]), float(K[5]), tuple(float(d) for d in msg.D))  # fmt: skip
