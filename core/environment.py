"""The robot against the depth camera's point cloud: build once per depth frame, query per step.

Structure choice, measured on this 2-core machine (``armimic bench feasibility`` repeats it):
scipy's ``cKDTree`` builds in a few ms for the ~10-40k voxels of a 640x480 frame and answers
one batched nearest-neighbour query of ~100 capsule-axis samples in ~0.1 ms, giving distances;
coal's octree takes longer to build for the same points (``makeOctree``), has no incremental
update in the bindings, and its distance query is slow and reads ~res/2 low. So: KD-tree.

Clearance of a capsule = distance from its axis segment to the nearest cloud point minus its
radius. The axis is sampled every 2 voxels: the sampled distance is at most one voxel above the
true one, and where that uncertainty straddles the collision margin the exact point-segment
distance over the candidate points decides, so contact decisions are exact for the cloud.
Clearances are capped at ``max_clearance`` (10 cm by default): the nearest-neighbour search
stops there, which is what keeps a query near 0.1 ms.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from core.geometry import point_segment_distance, points_in_capsule
from core.kinematics import joint_frames
from core.poses import FloatArray, as_pose
from core.robot import GRIPPER, LINK_CAPSULES

#: Capsule endpoints in their DH frames, homogeneous (n, 4), with the frame index of each.
_P0_LOCAL = np.array([(*c.p0, 1.0) for c in LINK_CAPSULES])
_P1_LOCAL = np.array([(*c.p1, 1.0) for c in LINK_CAPSULES])
_FRAME = np.array([c.frame for c in LINK_CAPSULES])
_RADIUS = np.array([c.radius for c in LINK_CAPSULES])
#: The finger capsules and the side (tool0 x sign) each sits on.
_FINGER = np.array([i for i, c in enumerate(LINK_CAPSULES) if c.name.startswith("finger_")])
_FINGER_SIDE = np.sign([LINK_CAPSULES[i].p0[0] for i in _FINGER])


def _finger_x(opening_m: float) -> float:
    """tool0 x [m] of a finger capsule's axis (sign: its side) with the pads ``opening_m``
    apart."""
    if not (math.isfinite(opening_m) and 0.0 <= opening_m <= GRIPPER.stroke + 1e-9):
        raise ValueError(f"opening_m must be in [0, {GRIPPER.stroke}] [m], got {opening_m}")
    return 0.5 * opening_m + GRIPPER.finger_radius


#: Grasp-zone centre in tool0: between the finger pads.
_GRASP_CENTRE_TOOL0 = np.array([0.0, 0.0, GRIPPER.tcp_depth, 1.0])

_CELL_BIAS = 1 << 20

ExcludeCapsule = tuple[Sequence[float], Sequence[float], float]


def capsules_in_base(
    q: object, frames: FloatArray | None = None, opening_m: float | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Axes of :data:`LINK_CAPSULES` in the base frame: (p0 (n, 3), p1 (n, 3), radius (n,)) [m].

    frames: precomputed :func:`joint_frames` of q (skips recomputing them); opening_m: distance
    between the finger pads [m] to place the fingers at (None: fully open, as the collision
    model has them).
    """
    F = joint_frames(q) if frames is None else frames
    Fc = F[_FRAME]
    p0_local, p1_local = _P0_LOCAL, _P1_LOCAL
    if opening_m is not None:
        x = _finger_x(opening_m)
        p0_local, p1_local = _P0_LOCAL.copy(), _P1_LOCAL.copy()
        p0_local[_FINGER, 0] = p1_local[_FINGER, 0] = _FINGER_SIDE * x
    p0 = np.einsum("nij,nj->ni", Fc, p0_local)[:, :3]
    p1 = np.einsum("nij,nj->ni", Fc, p1_local)[:, :3]
    return p0, p1, _RADIUS.copy()


def _check_positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return float(value)


def _check_depth(depth_m: object, depth_scale: float | None) -> tuple[NDArray[Any], float]:
    """The depth image and the factor to metres: float images are metres already; integer
    ones (a RealSense Z16 frame) need ``depth_scale`` [m per unit]. Converting only the
    pixels kept after striding saves a full-frame float copy."""
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be a 2-D (H, W) image, got shape {depth.shape}")
    if np.issubdtype(depth.dtype, np.floating):
        if depth_scale is not None:
            raise ValueError("depth_scale is only for integer depth images; float depth is [m]")
        return depth, 1.0
    if np.issubdtype(depth.dtype, np.integer):
        if depth_scale is None or not (math.isfinite(depth_scale) and depth_scale > 0):
            raise ValueError(
                f"integer depth_m ({depth.dtype}) needs depth_scale > 0 [m per unit], "
                f"got {depth_scale}"
            )
        return depth, float(depth_scale)
    raise ValueError(f"depth_m must be a float [m] or integer image, got dtype {depth.dtype}")


def _check_intrinsics(K: object) -> FloatArray:
    Km = np.asarray(K, dtype=np.float64)
    if Km.shape != (3, 3) or not np.all(np.isfinite(Km)) or Km[0, 0] <= 0 or Km[1, 1] <= 0:
        raise ValueError(f"K must be finite 3x3 intrinsics with fx, fy > 0, got {Km.tolist()}")
    return Km


def deproject(
    depth_m: object, K: object, stride: int = 1, depth_scale: float | None = None
) -> FloatArray:
    """Camera-frame points (M, 3) [m] of the valid pixels (finite, > 0) of a depth image.

    depth_m: (H, W) depth along the optical axis, float [m] or integer times depth_scale [m];
    K: 3x3 pinhole intrinsics [px]; stride: keep every stride-th pixel in u and v.
    """
    depth, scale = _check_depth(depth_m, depth_scale)
    Km = _check_intrinsics(K)
    fx, fy, cx, cy = Km[0, 0], Km[1, 1], Km[0, 2], Km[1, 2]
    z = depth[::stride, ::stride].astype(np.float64)
    if scale != 1.0:
        z *= scale
    v, u = np.nonzero(np.isfinite(z) & (z > 0.0))
    zz = z[v, u]
    return np.column_stack(((u * stride - cx) * zz / fx, (v * stride - cy) * zz / fy, zz))


def voxel_downsample(points: FloatArray, voxel: float) -> FloatArray:
    """One measured point per occupied voxel of edge ``voxel`` [m] (the first one seen).

    A real point rather than the voxel centre or mean, so an edge between two surfaces is not
    averaged into empty space; every dropped point is within voxel*sqrt(3) of a kept one.
    """
    if points.shape[0] == 0:
        return points
    # 21 bits per axis around a bias: unique keys for |p| < 2^20 voxels (10 km at 1 cm)
    cells = np.floor(points * (1.0 / voxel)).astype(np.int64) + _CELL_BIAS
    key = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
    _, first = np.unique(key, return_index=True)
    return points[first]


class Environment:
    """Obstacle points in the robot base frame, with per-link clearance queries.

    points_base: (M, 3) [m]; voxel: sampling edge the cloud was downsampled with [m];
    grasp_zone_radius: points this close to the grasp centre (between the fingers) belong to the
    grasped object and are ignored at query time [m]; ignore_links: capsules not checked (the
    base is bolted to the surface the camera sees); max_clearance: clearances are capped here [m].
    """

    def __init__(
        self,
        points_base: object,
        voxel: float = 0.01,
        grasp_zone_radius: float = GRIPPER.grasp_zone_radius,
        ignore_links: Sequence[str] = ("base",),
        max_clearance: float = 0.1,
    ) -> None:
        pts = np.asarray(points_base, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points_base must have shape (M, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("points_base must be finite")
        names = [c.name for c in LINK_CAPSULES]
        unknown = sorted(set(ignore_links) - set(names))
        if unknown:
            raise ValueError(f"ignore_links {unknown} are not capsules; valid: {names}")
        self.voxel = _check_positive("voxel", voxel)
        # Axis samples every two voxels: the sampled clearance is then at most one voxel high,
        # the resolution of the cloud itself, at half the query cost of one-voxel spacing.
        self.sample_step = 2.0 * self.voxel
        self.grasp_zone_radius = float(grasp_zone_radius)
        self.max_clearance = _check_positive("max_clearance", max_clearance)
        self.points = pts
        self.tree = cKDTree(pts, balanced_tree=False, compact_nodes=False) if len(pts) else None
        self.links = tuple(i for i, n in enumerate(names) if n not in set(ignore_links))
        self.link_names = tuple(names[i] for i in self.links)
        self._build_samples()

    def _build_samples(self) -> None:
        local, owner = [], []
        for slot, i in enumerate(self.links):
            length = float(np.linalg.norm(_P1_LOCAL[i] - _P0_LOCAL[i]))
            n = max(2, math.ceil(length / self.sample_step) + 1)
            t = np.linspace(0.0, 1.0, n)[:, None]
            local.append((1.0 - t) * _P0_LOCAL[i] + t * _P1_LOCAL[i])
            owner.append(np.full(n, slot))
        self._sample_local = np.vstack(local)
        owner_arr = np.concatenate(owner)
        fingers = np.isin(np.array(self.links)[owner_arr], _FINGER)
        self._finger_rows = np.flatnonzero(fingers)
        self._finger_sign = np.sign(self._sample_local[self._finger_rows, 0])
        self._sample_frame = _FRAME[np.array(self.links)][owner_arr]
        self._starts = np.flatnonzero(np.r_[True, owner_arr[1:] != owner_arr[:-1]])
        self._radius = _RADIUS[np.array(self.links)]
        self._bound = self.max_clearance + float(self._radius.max()) + self.sample_step

    @classmethod
    def from_depth(
        cls,
        depth_m: object,
        K: object,
        T_base_cam: object,
        exclude: Sequence[ExcludeCapsule] = (),
        voxel: float = 0.01,
        max_range: float = 2.0,
        depth_scale: float | None = None,
        **kwargs: object,
    ) -> Environment:
        """Environment from one depth frame.

        depth_m: (H, W) depth, float [m] or integer units of ``depth_scale`` [m] (0 or
        non-finite = no return); K: 3x3 intrinsics [px];
        T_base_cam: camera optical frame in the robot base (4x4); exclude: capsules (p0, p1,
        radius) in the base frame [m] whose points are dropped (the operator's tracked hand and
        forearm); voxel: downsampling edge [m]; max_range: farther returns are dropped [m].
        Other keyword arguments go to :class:`Environment`.
        """
        voxel = _check_positive("voxel", voxel)
        max_range = _check_positive("max_range", max_range)
        T = as_pose(T_base_cam, "T_base_cam")
        depth, scale = _check_depth(depth_m, depth_scale)
        Km = _check_intrinsics(K)
        # Skip pixels while their footprint stays under half a voxel at the nearest return:
        # every voxel a surface crosses still receives >= 2 samples per edge. The nearest
        # return is read at half resolution (NaN fails the comparison, so it drops out).
        half = depth[::2, ::2]
        valid = half[(half > 0.0) & (half < np.inf)]
        stride = 1
        if valid.size:
            f = float(min(Km[0, 0], Km[1, 1]))
            stride = max(1, int(0.5 * voxel * f / (float(valid.min()) * scale)))
        cam = deproject(depth, Km, stride, depth_scale)
        cam = cam[cam[:, 2] <= max_range]
        pts = cam @ T[:3, :3].T + T[:3, 3]
        pts = voxel_downsample(pts, voxel)
        for k, cap in enumerate(exclude):
            try:
                p0, p1, r = np.asarray(cap[0], float), np.asarray(cap[1], float), float(cap[2])
            except (TypeError, ValueError, IndexError) as exc:
                raise ValueError(f"exclude[{k}] must be (p0, p1, radius), got {cap!r}") from exc
            if p0.shape != (3,) or p1.shape != (3,) or not math.isfinite(r) or r < 0:
                raise ValueError(f"exclude[{k}] must be (p0 (3,), p1 (3,), radius >= 0) [m]")
            pts = pts[~points_in_capsule(pts, p0, p1, r)]
        return cls(pts, voxel=voxel, **kwargs)  # type: ignore[arg-type]

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def grasp_centre(self, frames: FloatArray) -> FloatArray:
        """Grasp-zone centre in the base frame [m] for precomputed joint frames."""
        return (frames[6] @ _GRASP_CENTRE_TOOL0)[:3]

    def clearances(self, q: object, frames: FloatArray | None = None) -> dict[str, float]:
        """Clearance [m] of each checked link capsule to the cloud, capped at max_clearance.

        Sampled along the axis: never below the exact value and at most one voxel above it.
        q: joints [rad]; frames: precomputed :func:`joint_frames` of q.
        """
        return self.query(q, None, frames)[0]

    def in_collision(
        self, q: object, margin: float = 0.0, frames: FloatArray | None = None
    ) -> bool:
        """True when some checked link is closer than ``margin`` [m] to the cloud (exact)."""
        return self.query(q, margin, frames)[1]

    def query(
        self, q: object, margin: float | None = 0.0, frames: FloatArray | None = None,
        opening_m: float | None = None,
    ) -> tuple[dict[str, float], bool]:  # fmt: skip
        """(clearances, in collision) in one pass; see :meth:`clearances`.

        margin [m]: a link collides when its exact clearance is below it. The sampled clearance
        c_s bounds the exact one from [c_s - step/2, c_s] (step = 2 voxels), so only links with
        c_s in [margin, margin + step/2) need the exact distance. margin None skips the
        decision. opening_m: distance between the finger pads [m] to check the fingers at
        (None: fully open, as the collision model has them).
        """
        F = joint_frames(q) if frames is None else frames
        if self.tree is None:
            return dict.fromkeys(self.link_names, self.max_clearance), False
        local = self._sample_local
        if opening_m is not None:
            local = local.copy()
            local[self._finger_rows, 0] = self._finger_sign * _finger_x(opening_m)
        samples = np.einsum("sij,sj->si", F[self._sample_frame], local)[:, :3]
        centre = self.grasp_centre(F)
        dmin = np.minimum.reduceat(self._nearest_outside_zone(samples, centre), self._starts)
        clear = dmin - self._radius
        colliding = False
        if margin is not None:
            colliding = bool(np.any(clear < margin))
            if not colliding:
                for slot in np.flatnonzero(clear < margin + 0.5 * self.sample_step):
                    exact = self._exact(F, int(slot), samples, float(dmin[slot]), centre,
                                        opening_m)  # fmt: skip
                    clear[slot] = exact
                    colliding = colliding or exact < margin
        capped = np.minimum(clear, self.max_clearance).tolist()
        return dict(zip(self.link_names, capped, strict=True)), colliding

    def _in_zone(self, idx: NDArray[np.intp], centre: FloatArray) -> NDArray[np.bool_]:
        diff = self.points[idx] - centre
        return np.einsum("ij,ij->i", diff, diff) < self.grasp_zone_radius**2

    def _nearest_outside_zone(self, samples: FloatArray, centre: FloatArray) -> FloatArray:
        """Distance from each sample to the nearest point outside the grasp zone (inf = none
        within the query bound). Where the k nearest all lie in the zone, the k-th distance is
        returned: a lower bound, so the answer errs towards collision."""
        assert self.tree is not None
        d, idx = self.tree.query(samples, k=1, distance_upper_bound=self._bound)
        hit = np.flatnonzero(np.isfinite(d))
        blocked = hit[self._in_zone(idx[hit], centre)]
        k = 16
        while blocked.size:
            kk = min(k, len(self))
            dk, ik = self.tree.query(samples[blocked], k=kk, distance_upper_bound=self._bound)
            found = np.isfinite(dk)
            ok = np.zeros_like(found)
            ok[found] = ~self._in_zone(ik[found], centre)
            ok |= ~found  # past the bound: nothing closer outside the zone either
            first = np.argmax(ok, axis=1)
            has = ok[np.arange(len(blocked)), first]
            d[blocked[has]] = dk[has, first[has]]
            rest = blocked[~has]
            if kk == len(self):
                d[rest] = np.inf  # every point was looked at: none lies outside the zone
                break
            if k >= 1024:
                d[rest] = dk[~has, -1]
                break
            blocked, k = rest, k * 8
        return np.asarray(d, dtype=np.float64)

    def _exact(self, F: FloatArray, slot: int, samples: FloatArray, dmin: float,
               centre: FloatArray, opening_m: float | None = None) -> float:
        """Exact clearance of one capsule over the points that can be its nearest."""
        assert self.tree is not None
        i = self.links[slot]
        sel = slice(self._starts[slot],
                    self._starts[slot + 1] if slot + 1 < len(self._starts) else None)
        groups = self.tree.query_ball_point(samples[sel], dmin + 0.5 * self.sample_step,
                                            return_sorted=False)
        cand = np.unique(np.concatenate([np.asarray(g, dtype=np.int64) for g in groups]))
        cand = cand[~self._in_zone(cand, centre)] if cand.size else cand
        if cand.size == 0:
            return float(dmin - self._radius[slot])
        a, b = _P0_LOCAL[i].copy(), _P1_LOCAL[i].copy()
        if opening_m is not None and i in _FINGER:
            a[0] = b[0] = np.sign(a[0]) * _finger_x(opening_m)
        p0, p1 = (F[_FRAME[i]] @ a)[:3], (F[_FRAME[i]] @ b)[:3]
        return float(point_segment_distance(self.points[cand], p0, p1).min() - self._radius[slot])
