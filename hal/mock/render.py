"""A vectorised numpy ray caster for simple primitives (planes, boxes, capsules, capped cones)
with a z-buffer. Exact per-pixel depth, Lambert shading. Planes and box faces are flat: their
inverse depth and inside tests are linear in the pixel's normalised coordinates, so each costs a
few broadcast adds; curved primitives only touch the pixels inside their projected bounding
circle. A scene of ~50 primitives renders at 640x480 in ~30 ms on one core.

Frames: primitives are given in world; the camera pose ``T_world_cam`` is an optical frame
(z forward, x right, y down). Depth is the optical z distance [m] (what a RealSense reports).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hal.types import CameraIntrinsics, FloatArray

F32 = NDArray[np.float32]
#: Light direction in world (from above, over the operator's left shoulder).
LIGHT_WORLD = np.array([-0.35, 0.45, 0.82]) / np.linalg.norm([-0.35, 0.45, 0.82])
AMBIENT = 0.38
NEAR_M = 0.05


@dataclass(frozen=True, slots=True)
class Box:
    """Oriented box: centre pose T (4x4, world), half extents [m], RGB colour."""

    T: FloatArray
    half: tuple[float, float, float]
    color: tuple[int, int, int]


@dataclass(frozen=True, slots=True)
class DrawnCapsule:
    """Segment p0-p1 [m] (world) swept by a sphere of ``radius``."""

    p0: FloatArray
    p1: FloatArray
    radius: float
    color: tuple[int, int, int]


@dataclass(frozen=True, slots=True)
class Cone:
    """Capped cone (cylinder when radii are equal) from p0 (radius r0) to p1 (radius r1), world.

    cap_color: colour of the p1 cap, or of the inside when hollow. wall: wall thickness [m] of
    an open-topped hollow cone (a bowl); 0 draws a solid one.
    """

    p0: FloatArray
    p1: FloatArray
    r0: float
    r1: float
    color: tuple[int, int, int]
    cap_color: tuple[int, int, int] | None = None
    wall: float = 0.0


@dataclass(frozen=True, slots=True)
class Plane:
    """Infinite plane through ``point`` with unit ``normal`` (world), seen from the normal side.

    Cheaper than a huge box for floors and walls: one dot product per pixel.
    """

    point: FloatArray
    normal: FloatArray
    color: tuple[int, int, int]


@dataclass(frozen=True, slots=True)
class TexturedQuad:
    """A flat grayscale picture (a printed sheet, a marker) lying in the z = 0 plane of its frame
    ``T`` (4x4, world), seen from the -z side (the board convention: z points into the sheet).
    Texture pixel (u, v)'s centre is the frame point (origin + ((u, v) + 0.5) / px_per_m, 0)
    [m]. ``mips``: the texture and its 2x, 4x, ... area-averaged reductions (``mipmaps``); each
    drawing samples, bilinearly, the level whose texels are about a pixel's footprint, so edges
    are anti-aliased as a real camera's pixels average them."""

    T: FloatArray
    mips: tuple[F32, ...]
    px_per_m: float
    origin: tuple[float, float]


def mipmaps(texture: NDArray[np.uint8], levels: int = 6) -> tuple[F32, ...]:
    """``texture`` as float32 and its area-averaged halvings (``levels`` in all, each level's
    pixel covering 2x2 of the one before; sizes rounded down, so a level's pixel centres keep
    the convention at twice the texel size)."""
    out = [texture.astype(np.float32)]
    for _ in range(levels - 1):
        t = out[-1]
        h, w = t.shape[0] // 2 * 2, t.shape[1] // 2 * 2
        if h < 2 or w < 2:
            break
        t = t[:h, :w]
        out.append(0.25 * (t[0::2, 0::2] + t[1::2, 0::2] + t[0::2, 1::2] + t[1::2, 1::2]))
    return tuple(out)


Primitive = Box | DrawnCapsule | Cone | Plane | TexturedQuad

#: Capsules longer than this many radii are drawn as several shorter ones (their union is the
#: same solid) so that each covers a tight pixel rectangle.
CAPSULE_PIECE_RADII = 3.0


@dataclass
class Camera:
    """A pinhole camera: intrinsics plus the unit ray of every pixel in its optical frame."""

    intrinsics: CameraIntrinsics
    rays: F32 = field(init=False, repr=False)
    ray_z: F32 = field(init=False, repr=False)
    a_u: F32 = field(init=False, repr=False)
    b_v: F32 = field(init=False, repr=False)
    max_ray_len: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        k = self.intrinsics
        # OpenCV's convention, as every deprojection here uses: pixel (u, v)'s centre is at
        # integer (u, v), the ray (u - cx, v - cy) / f
        u, v = np.meshgrid(np.arange(k.width, dtype=np.float32),
                           np.arange(k.height, dtype=np.float32))  # fmt: skip
        d = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        self.rays = d.astype(np.float32)
        self.ray_z = self.rays[..., 2].copy()
        # the pixel ray scaled to unit optical z is (a[u], b[v], 1): a plane's inverse depth is
        # then separable in u and v, one broadcast add per plane instead of a 3-vector dot
        self.a_u = ((np.arange(k.width) - k.cx) / k.fx).astype(np.float32)
        self.b_v = ((np.arange(k.height) - k.cy) / k.fy).astype(np.float32)
        self.max_ray_len = float(np.sqrt(1.0 + np.abs(self.a_u).max() ** 2
                                         + np.abs(self.b_v).max() ** 2))  # fmt: skip

    def rect_points(self, pts: FloatArray) -> tuple[int, int, int, int] | None:
        """Pixel rectangle covering points (camera frame, N x 3); whole image if any is behind."""
        k = self.intrinsics
        if np.any(pts[:, 2] < NEAR_M):
            return 0, k.height, 0, k.width
        u = k.cx + k.fx * pts[:, 0] / pts[:, 2]
        v = k.cy + k.fy * pts[:, 1] / pts[:, 2]
        u0, u1 = int(max(u.min() - 1, 0)), int(min(u.max() + 2, k.width))
        v0, v1 = int(max(v.min() - 1, 0)), int(min(v.max() + 2, k.height))
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1

    def rect(self, center: FloatArray, radius: float) -> tuple[int, int, int, int] | None:
        """Pixel rectangle (v0, v1, u0, u1) covering a sphere (camera frame), None if off-screen."""
        k = self.intrinsics
        z = float(center[2])
        if z + radius < NEAR_M:
            return None
        if z - radius < NEAR_M:
            return 0, k.height, 0, k.width
        # the projected circle's extent from the sphere's silhouette cone
        s = radius / np.sqrt(max(z * z - radius * radius, 1e-9))
        cu, cv = k.cx + k.fx * center[0] / z, k.cy + k.fy * center[1] / z
        tan_x, tan_y = center[0] / z, center[1] / z
        ru = k.fx * s * (1.0 + tan_x * tan_x) + 2.0
        rv = k.fy * s * (1.0 + tan_y * tan_y) + 2.0
        u0, u1 = int(max(cu - ru, 0)), int(min(cu + ru + 1, k.width))
        v0, v1 = int(max(cv - rv, 0)), int(min(cv + rv + 1, k.height))
        if u0 >= u1 or v0 >= v1:
            return None
        return v0, v1, u0, u1


class Frame:
    """A colour + depth buffer being drawn into (float32 shading, depth [m], inf = nothing)."""

    def __init__(self, cam: Camera, T_world_cam: FloatArray) -> None:
        self.cam = cam
        k = cam.intrinsics
        self.T_cam_world = np.linalg.inv(T_world_cam)
        self.color = np.zeros((k.height, k.width, 3), dtype=np.float32)
        self.depth = np.full((k.height, k.width), np.inf, dtype=np.float32)
        self.light = (self.T_cam_world[:3, :3] @ LIGHT_WORLD).astype(np.float32)

    def copy_from(self, other: Frame) -> None:
        np.copyto(self.color, other.color)
        np.copyto(self.depth, other.depth)

    def to_cam(self, p: FloatArray) -> FloatArray:
        return self.T_cam_world[:3, :3] @ p + self.T_cam_world[:3, 3]

    def draw_all(self, prims: list[Primitive]) -> None:
        """Draw every primitive; the planes go in one pass (they cover the whole image)."""
        planes = [p for p in prims if isinstance(p, Plane)]
        if planes:
            self._planes(planes)
        for prim in prims:
            if not isinstance(prim, Plane):
                self.draw(prim)

    def _planes(self, planes: list[Plane]) -> None:
        """Nearest visible plane per pixel: the largest positive inverse depth 1/z, which for a
        plane n.x = offset is (n0 a[u] + n1 b[v] + n2) / offset."""
        cam = self.cam
        k = cam.intrinsics
        best = np.zeros((k.height, k.width), dtype=np.float32)
        which = np.zeros((k.height, k.width), dtype=np.uint8)
        lut = np.zeros((len(planes), 3), dtype=np.float32)
        for i, pl in enumerate(planes):
            n = self.T_cam_world[:3, :3] @ pl.normal
            offset = float(n @ self.to_cam(pl.point))
            if offset >= 0:  # camera behind the plane: it cannot be seen
                continue
            shade = AMBIENT + (1.0 - AMBIENT) * max(float(n @ self.light), 0.0)
            lut[i] = np.asarray(pl.color, dtype=np.float32) * shade
            nx, ny, nz = (float(x) for x in n / offset)
            inv_z = (nx * cam.a_u)[None, :] + (ny * cam.b_v + nz)[:, None]
            if -offset / cam.max_ray_len <= NEAR_M:  # some of it may be nearer than NEAR_M
                inv_z[inv_z >= 1.0 / NEAR_M] = 0.0
            nearer = inv_z > best
            np.copyto(best, inv_z, where=nearer)
            which[nearer] = i
        with np.errstate(divide="ignore"):
            depth = 1.0 / best
        win = (best > 0) & (depth < self.depth)
        self.depth[win] = depth[win]
        self.color[win] = lut[which[win]]

    def draw(self, prim: Primitive) -> None:
        if isinstance(prim, Box):
            self._box(prim)
        elif isinstance(prim, DrawnCapsule):
            length = float(np.linalg.norm(prim.p1 - prim.p0))
            n = max(1, int(np.ceil(length / (CAPSULE_PIECE_RADII * prim.radius))))
            for i in range(n):
                a = prim.p0 + (prim.p1 - prim.p0) * (i / n)
                b = prim.p0 + (prim.p1 - prim.p0) * ((i + 1) / n)
                self._capsule(DrawnCapsule(a, b, prim.radius, prim.color))
        elif isinstance(prim, Plane):
            self._planes([prim])
        elif isinstance(prim, TexturedQuad):
            self._textured(prim)
        else:
            self._cone(prim)

    def _commit(
        self,
        rect: tuple[int, int, int, int],
        t: F32,
        normal: F32 | Callable[[NDArray[np.bool_]], F32],
        color: object,
        hit: NDArray[np.bool_], alt: tuple[NDArray[np.bool_], object] | None = None,
    ) -> None:  # fmt: skip
        v0, v1, u0, u1 = rect
        depth = t * self.cam.ray_z[v0:v1, u0:u1]
        zb = self.depth[v0:v1, u0:u1]
        win = hit & (depth < zb)
        if not win.any():
            return
        zb[win] = depth[win]
        n_win = normal(win) if callable(normal) else normal[win]
        shade = AMBIENT + (1.0 - AMBIENT) * np.clip(n_win @ self.light, 0.0, 1.0)
        rgb = np.broadcast_to(np.asarray(color, dtype=np.float32), (int(win.sum()), 3)).copy()
        if alt is not None:
            mask, alt_color = alt
            rgb[mask[win]] = np.asarray(alt_color, dtype=np.float32)
        self.color[v0:v1, u0:u1][win] = rgb * shade[:, None]

    def _box(self, b: Box) -> None:
        """A box as its (at most three) faces turned to the camera, each a flat-shaded quad."""
        T = self.T_cam_world @ b.T
        R, o = T[:3, :3], T[:3, 3]
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            for sign in (-1.0, 1.0):
                n = sign * R[:, i]
                c = o + sign * b.half[i] * R[:, i]
                if n @ c >= 0:  # back face
                    continue
                u, v = b.half[j] * R[:, j], b.half[k] * R[:, k]
                self._quad(np.array([c + u + v, c - u + v, c - u - v, c + u - v]), n, b.color)

    def _quad(self, corners: FloatArray, n: FloatArray, color: tuple[int, int, int]) -> None:
        """Fill the planar convex quad ``corners`` (4x3, camera frame, in order) with outward
        normal ``n``. A ray (a, b, 1) is inside when it is on the inner side of the four planes
        through the camera and an edge; those tests and the inverse depth are linear in a and
        b, so each costs one broadcast add, and corners behind the camera need no clipping."""
        rect = self.cam.rect_points(corners)
        if rect is None:
            return
        v0, v1, u0, u1 = rect
        a, bv = self.cam.a_u[u0:u1], self.cam.b_v[v0:v1]
        centre = corners.mean(axis=0)
        inside = np.ones((v1 - v0, u1 - u0), dtype=bool)
        for m in range(4):
            e = np.cross(corners[m], corners[(m + 1) % 4])
            e = e if e @ centre > 0 else -e
            inside &= (float(e[0]) * a)[None, :] + (float(e[1]) * bv + float(e[2]))[:, None] >= 0
        nx, ny, nz = (float(x) for x in n / float(n @ centre))
        inv_z = (nx * a)[None, :] + (ny * bv + nz)[:, None]
        with np.errstate(divide="ignore"):
            depth = (1.0 / inv_z).astype(np.float32)
        zb = self.depth[v0:v1, u0:u1]
        win = inside & (depth > NEAR_M) & (depth < zb)
        zb[win] = depth[win]
        shade = AMBIENT + (1.0 - AMBIENT) * max(float(n @ self.light), 0.0)
        self.color[v0:v1, u0:u1][win] = np.asarray(color, dtype=np.float32) * shade

    def _textured(self, q: TexturedQuad) -> None:
        """The quad's rectangle like ``_quad``; each pixel that wins the z-buffer takes the
        texture under its ray's hit point (ray (a, b, 1) * depth, mapped into the quad's frame)
        from the mip level nearest the pixel footprint, bilinearly."""
        T = self.T_cam_world @ q.T
        R, o = T[:3, :3], T[:3, 3]
        n = -R[:, 2]  # the picture faces -z of its frame
        if n @ o >= 0:  # seen from behind
            return
        h, w = q.mips[0].shape
        x0, y0 = q.origin
        x1, y1 = x0 + w / q.px_per_m, y0 + h / q.px_per_m
        corners = np.array([o + R @ (x, y, 0.0) for x, y in ((x0, y0), (x1, y0), (x1, y1),
                                                             (x0, y1))])  # fmt: skip
        rect = self.cam.rect_points(corners)
        if rect is None:
            return
        v0, v1, u0, u1 = rect
        a, bv = self.cam.a_u[u0:u1], self.cam.b_v[v0:v1]
        nx, ny, nz = (float(x) for x in n / float(n @ o))
        inv_z = (nx * a)[None, :] + (ny * bv + nz)[:, None]
        with np.errstate(divide="ignore"):
            depth = (1.0 / inv_z).astype(np.float32)
        zb = self.depth[v0:v1, u0:u1]
        vi, ui = np.nonzero((inv_z > 0) & (depth > NEAR_M) & (depth < zb))
        if len(vi) == 0:
            return
        z = depth[vi, ui].astype(np.float64)
        # hit point in the quad's frame: R^T (z (a, b, 1) - o), x and y rows only
        px = (R[0, 0] * a[ui] + R[1, 0] * bv[vi] + R[2, 0]) * z - float(R[:, 0] @ o)
        py = (R[0, 1] * a[ui] + R[1, 1] * bv[vi] + R[2, 1]) * z - float(R[:, 1] @ o)
        inside = (px >= x0) & (px < x1) & (py >= y0) & (py < y1)
        vi, ui, px, py = vi[inside], ui[inside], px[inside], py[inside]
        if len(vi) == 0:
            return
        zb[vi, ui] = depth[vi, ui]
        # one level for the whole quad: texels no larger than the median pixel's footprint on
        # the plane across the foreshortening (its short side) [m]
        k = self.cam.intrinsics
        footprint = float(np.median(z)) / (0.5 * (k.fx + k.fy))
        level = int(np.clip(np.floor(np.log2(max(footprint * q.px_per_m, 1.0))), 0,
                            len(q.mips) - 1))  # fmt: skip
        tex = q.mips[level]
        scale = q.px_per_m / 2**level
        tu = (px - x0) * scale - 0.5
        tv = (py - y0) * scale - 0.5
        iu = np.clip(np.floor(tu).astype(np.int64), 0, tex.shape[1] - 2)
        iv = np.clip(np.floor(tv).astype(np.int64), 0, tex.shape[0] - 2)
        fu = np.clip(tu - iu, 0.0, 1.0).astype(np.float32)
        fv = np.clip(tv - iv, 0.0, 1.0).astype(np.float32)
        top = tex[iv, iu] * (1 - fu) + tex[iv, iu + 1] * fu
        bottom = tex[iv + 1, iu] * (1 - fu) + tex[iv + 1, iu + 1] * fu
        shade = AMBIENT + (1.0 - AMBIENT) * max(float(n @ self.light), 0.0)
        gray = (top * (1 - fv) + bottom * fv) * shade
        self.color[v0:v1, u0:u1][vi, ui] = gray[:, None]

    def _capsule(self, c: DrawnCapsule) -> None:
        a, b = self.to_cam(c.p0), self.to_cam(c.p1)
        r = c.radius
        rect = self.cam.rect(0.5 * (a + b), 0.5 * float(np.linalg.norm(b - a)) + r)
        if rect is None:
            return
        v0, v1, u0, u1 = rect
        d = self.cam.rays[v0:v1, u0:u1]
        ba = (b - a).astype(np.float32)
        oa = (-a).astype(np.float32)
        baba = float(ba @ ba)
        bard = d @ ba
        baoa = float(ba @ oa)
        rdoa = d @ oa
        oaoa = float(oa @ oa)
        qa = baba - bard * bard
        qb = baba * rdoa - baoa * bard
        qc = baba * oaoa - baoa * baoa - r * r * baba
        disc = qb * qb - qa * qc
        with np.errstate(invalid="ignore", divide="ignore"):
            t_body = (-qb - np.sqrt(disc)) / qa
        y = baoa + t_body * bard
        body = (disc >= 0) & (y > 0) & (y < baba)
        # end caps: the sphere at whichever end the body test fell off
        oc = np.where((y <= 0)[..., None], oa, (-b).astype(np.float32))
        cb = np.einsum("ijk,ijk->ij", d, oc)
        cc = np.einsum("ijk,ijk->ij", oc, oc) - r * r
        cdisc = cb * cb - cc
        with np.errstate(invalid="ignore"):
            t_cap = -cb - np.sqrt(cdisc)
        t = np.where(body, t_body, np.where(cdisc > 0, t_cap, np.inf))
        hit = np.isfinite(t) & (t > NEAR_M)
        a32 = a.astype(np.float32)

        def normals(mask: NDArray[np.bool_]) -> F32:
            p = d[mask] * t[mask][:, None]
            s = np.clip(((p - a32) @ ba) / baba, 0.0, 1.0)
            out = (p - (a32 + s[:, None] * ba)) / r
            return out.astype(np.float32, copy=False)

        self._commit(rect, np.where(hit, t, np.inf).astype(np.float32), normals, c.color, hit)

    def _cone(self, c: Cone) -> None:
        pa, pb = self.to_cam(c.p0), self.to_cam(c.p1)
        ra, rb = c.r0, c.r1
        rect = self.cam.rect(0.5 * (pa + pb), 0.5 * float(np.linalg.norm(pb - pa)) + max(ra, rb))
        if rect is None:
            return
        v0, v1, u0, u1 = rect
        d = self.cam.rays[v0:v1, u0:u1]
        axis_n = ((pb - pa) / np.linalg.norm(pb - pa)).astype(np.float32)
        m1 = float(-pa @ (pb - pa))
        m9 = float(-pb @ (pb - pa))
        with np.errstate(invalid="ignore", divide="ignore"):
            t_out, n_out = _cone_surface(pa, pb, ra, rb, d, far=False)
            t_in = np.full(d.shape[:2], np.inf, dtype=np.float32)
            n_in = n_out
            if m1 < 0.0:  # the camera is below the p0 cap's plane: it may see that cap
                t, ok = _disk(pa, ra, axis_n, d)
                n_in = np.broadcast_to(-axis_n, d.shape)
                t_in = np.where(ok, t, np.inf).astype(np.float32)
            elif m9 > 0.0:  # above the p1 cap's plane: the cap, or the inside when hollow
                t, ok = _disk(pb, rb, axis_n, d)
                if c.wall > 0.0:
                    t_in, n_in, ok = self._inside(c, pa, pb, axis_n, d, t, ok)
                else:
                    t_in = np.where(ok, t, np.inf).astype(np.float32)
                    n_in = np.broadcast_to(axis_n, d.shape)
        use_in = t_in < t_out
        t_hit = np.minimum(t_in, t_out).astype(np.float32)
        hit = np.isfinite(t_hit)
        n = np.where(use_in[..., None], n_in, n_out).astype(np.float32)
        alt = (use_in & (m9 > 0.0), c.cap_color) if c.cap_color is not None else None
        self._commit(rect, t_hit, n, c.color, hit, alt)

    def _inside(
        self, c: Cone, pa: FloatArray, pb: FloatArray, axis_n: F32, d: F32, t_top: F32,
        in_top: NDArray[np.bool_],
    ) -> tuple[F32, F32, NDArray[np.bool_]]:  # fmt: skip
        """Hits inside an open-topped hollow cone seen through its opening (rays crossing the
        top disk): the far side of the inner wall, or the inner bottom."""
        w = c.wall
        pa_in = pa + axis_n * w
        opening, _ = _disk(pb, c.r1 - w, axis_n, d)
        through = in_top & np.isfinite(opening)
        t_wall, n_wall = _cone_surface(pa_in, pb, c.r0 - w, c.r1 - w, d, far=True)
        t_bot, ok_bot = _disk(pa_in, c.r0 - w, axis_n, d)
        t_bot = np.where(ok_bot, t_bot, np.inf)
        inner = np.minimum(t_wall, t_bot)
        n_inner = np.where((t_bot < t_wall)[..., None], axis_n, -n_wall)
        # the rim ring (top disk outside the opening) shows the outer colour via the body test
        t = np.where(through, inner, np.inf).astype(np.float32)
        return t, n_inner.astype(np.float32), through

    def image(self, post: Callable[[F32], None] | None = None) -> tuple[NDArray[np.uint8], F32]:
        """(colour uint8 HxWx3, depth float32 [m], 0 where nothing was hit).

        post: applied in place to the float colour before quantisation (sensor effects)."""
        if post is not None:
            post(self.color)
        color = np.clip(self.color, 0, 255).astype(np.uint8)
        depth = np.where(np.isfinite(self.depth), self.depth, 0.0).astype(np.float32)
        return color, depth


def _disk(center: FloatArray, radius: float, axis: F32, d: F32) -> tuple[F32, NDArray[np.bool_]]:
    """Ray parameter where rays ``d`` (from the origin) cross the plane through ``center`` normal
    to ``axis``, and whether that crossing lies within ``radius`` of ``center``."""
    t = (center @ axis) / (d @ axis)
    q = d * t[..., None] - center.astype(np.float32)
    ok = (np.einsum("ijk,ijk->ij", q, q) < radius * radius) & (t > NEAR_M)
    return t.astype(np.float32), ok


def _cone_surface(
    pa: FloatArray, pb: FloatArray, ra: float, rb: float, d: F32, far: bool
) -> tuple[F32, F32]:
    """Ray parameter and outward normal of the lateral surface of the cone pa(ra)-pb(rb) for
    rays ``d`` from the origin: the near (entry) or far (exit) root, inf where missed."""
    ba = pb - pa
    oa = -pa
    m0 = float(ba @ ba)
    m1 = float(oa @ ba)
    m5 = float(oa @ oa)
    m2 = d @ ba.astype(np.float32)
    m3 = d @ oa.astype(np.float32)
    rr = ra - rb
    hy = m0 + rr * rr
    k2 = m0 * m0 - m2 * m2 * hy
    k1 = m0 * m0 * m3 - m1 * m2 * hy + m0 * ra * (rr * m2)
    k0 = m0 * m0 * m5 - m1 * m1 * hy + m0 * ra * (rr * m1 * 2.0 - m0 * ra)
    h = k1 * k1 - k2 * k0
    root = np.sqrt(h)
    t = (-k1 + root) / k2 if far else (-k1 - root) / k2
    y = m1 + t * m2
    ok = (h >= 0) & (y >= 0) & (y <= m0) & (t > NEAR_M)
    t = np.where(ok, t, np.inf)
    p = d * np.where(ok, t, 0.0)[..., None]
    n = m0 * (m0 * (oa + p) + rr * ba * ra) - ba * hy * y[..., None]
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    return t.astype(np.float32), n.astype(np.float32)
