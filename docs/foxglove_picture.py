"""Draw one moment of an episode file as docs/foxglove-layout.json lays it out, from the file's
foxglove messages alone (read with the stock ``mcap`` reader): the robot scene, hand scene and
depth cloud projected into the external camera (through ``/tf/*`` and ``/ext/calibration``), the
egocentric and depth images, the joint plot and the log. This is the picture in docs/foxglove.md
(npm offers no ready web build of Foxglove to screenshot).

    python docs/foxglove_picture.py EPISODE.mcap OUT.png [--at 0.5]
"""

from __future__ import annotations

import argparse
import bisect
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

W, H = 640, 480  # size of one image panel [px]


def _decode(data: bytes, flags: int) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise ValueError("an image in the episode does not decode")
    return np.asarray(img)


def _pose(p: Any) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([p.orientation.x, p.orientation.y, p.orientation.z,
                                    p.orientation.w]).as_matrix()  # fmt: skip
    T[:3, 3] = (p.position.x, p.position.y, p.position.z)
    return T


def _tf(m: Any) -> np.ndarray:
    T = np.eye(4)
    r, t = m.rotation, m.translation
    T[:3, :3] = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()
    T[:3, 3] = (t.x, t.y, t.z)
    return T


def read(path: str) -> dict[str, list[tuple[int, Any]]]:
    """Decoded protobuf messages by topic, as (log_time [ns], message), in time order."""
    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    factory = DecoderFactory()
    with open(path, "rb") as f:
        for sch, ch, msg in make_reader(f).iter_messages():
            decode = factory.decoder_for(ch.message_encoding, sch)
            if decode is not None:
                out[ch.topic].append((msg.log_time, decode(msg.data)))
    return out


def at(msgs: list[tuple[int, Any]], t: int) -> Any:
    """The latest message at or before t (the first one when all are later)."""
    i = bisect.bisect_right([m[0] for m in msgs], t) - 1
    return msgs[max(i, 0)][1]


def project(P_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    z = P_cam[:, 2]
    uv = (K @ (P_cam / np.where(z > 1e-6, z, 1.0)[:, None]).T).T[:, :2]
    return uv, z > 1e-6


def external_panel(m: dict[str, list[tuple[int, Any]]], t: int) -> np.ndarray:
    img = _decode(at(m["/ext/color"], t).data, cv2.IMREAD_COLOR)
    cal = m["/ext/calibration"][0][1]
    K = np.array(cal.K).reshape(3, 3)
    T_cam_world = np.linalg.inv(_tf(at(m["/tf/cam_ext"], t)))
    T_world_base = _tf(at(m["/tf/base"], t))

    def to_cam(P: np.ndarray, T_world_frame: np.ndarray) -> np.ndarray:
        Ph = np.c_[P, np.ones(len(P))]
        return (T_cam_world @ T_world_frame @ Ph.T).T[:, :3]

    cloud = at(m["/ext/cloud"], t)
    pts = np.frombuffer(cloud.data, "<f4").reshape(-1, 3).astype(np.float64)
    uv, ok = project(pts, K)
    shade = np.clip(pts[:, 2] * 120, 0, 255).astype(np.uint8).reshape(-1, 1)
    colors = np.asarray(cv2.applyColorMap(shade, cv2.COLORMAP_TURBO)).reshape(-1, 3)
    for (u, v), good, c in zip(uv, ok, colors, strict=True):
        if good:
            cv2.circle(img, (int(u), int(v)), 1, tuple(int(x) for x in c), -1)
    (robot,) = at(m["/robot/scene"], t).entities
    for cyl in robot.cylinders:
        T = _pose(cyl.pose)
        half = T[:3, 2] * cyl.size.z / 2
        ends = np.array([T[:3, 3] - half, T[:3, 3] + half])
        e_cam = to_cam(ends, T_world_base)
        (a, b), ok2 = project(e_cam, K)
        if ok2.all():
            width = max(2, int(K[0, 0] * cyl.size.x / e_cam[:, 2].mean()))
            color = tuple(int(255 * c) for c in (cyl.color.b, cyl.color.g, cyl.color.r))
            cv2.line(img, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), color, width,
                     cv2.LINE_AA)  # fmt: skip
    (hand,) = at(m["/hand/scene"], t).entities
    if hand.lines:
        P = np.array([(p.x, p.y, p.z) for p in hand.lines[0].points]).reshape(-1, 3)
        if len(P):
            uv, ok = project(to_cam(P, np.eye(4)), K)
            for i in range(0, len(uv) - 1, 2):
                if ok[i] and ok[i + 1]:
                    cv2.line(img, tuple(int(x) for x in uv[i]), tuple(int(x) for x in uv[i + 1]),
                             (60, 190, 255), 2, cv2.LINE_AA)  # fmt: skip
    return label(cv2.resize(img, (W, H)), "3D: robot scene, hand, cloud over /ext/color")


def label(img: np.ndarray, text: str) -> np.ndarray:
    cv2.rectangle(img, (0, 0), (img.shape[1], 22), (40, 40, 40), -1)
    cv2.putText(img, text, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (235, 235, 235), 1, cv2.LINE_AA)
    return img


def depth_panel(m: dict[str, list[tuple[int, Any]]], t: int) -> np.ndarray:
    d = _decode(at(m["/ext/depth"], t).data, cv2.IMREAD_UNCHANGED)
    vis = cv2.applyColorMap(np.clip(d / 2500.0 * 255, 0, 255).astype(np.uint8),
                            cv2.COLORMAP_TURBO)  # fmt: skip
    vis[d == 0] = 0
    return label(cv2.resize(vis, (W, H)), "/ext/depth (16-bit PNG, 0-2.5 m)")


def plot_panel(m: dict[str, list[tuple[int, Any]]], t: int, w: int, h: int) -> np.ndarray:
    img = np.full((h, w, 3), 250, np.uint8)
    js = m["/robot/joints"]
    ts = np.array([x[0] for x in js], dtype=np.float64)
    q = np.array([[j.position for j in x[1].joints[:6]] for x in js])
    names = [j.name for j in js[0][1].joints[:6]]
    lo, hi = q.min() - 0.1, q.max() + 0.1
    xs = 40 + (ts - ts[0]) / max(ts[-1] - ts[0], 1.0) * (img.shape[1] - 60)
    colors = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148),
              (75, 86, 140)]  # fmt: skip
    for k in range(6):
        ys = 40 + (hi - q[:, k]) / (hi - lo) * (h - 60)
        cv2.polylines(img, [np.c_[xs, ys].astype(np.int32)], False, colors[k], 2, cv2.LINE_AA)
        cv2.putText(img, names[k], (46 + 85 * k, 40), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colors[k], 1)
    x_now = int(40 + (t - ts[0]) / max(ts[-1] - ts[0], 1.0) * (img.shape[1] - 60))
    cv2.line(img, (x_now, 30), (x_now, h - 10), (0, 0, 0), 1)
    return label(img, "Plot: /robot/joints.joints[0..5].position [rad]")


def log_panel(m: dict[str, list[tuple[int, Any]]], w: int, h: int) -> np.ndarray:
    img = np.full((h, w, 3), 30, np.uint8)
    t0 = m["/robot/scene"][0][0]
    for i, (lt, msg) in enumerate(m["/log"][: (h - 40) // 17]):
        warn = msg.level >= 3
        text = f"{(lt - t0) / 1e9:6.2f}s {msg.name:11} {msg.message}"[: w // 7]
        cv2.putText(img, text, (8, 40 + 17 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (80, 200, 255) if warn else (220, 220, 220), 1, cv2.LINE_AA)  # fmt: skip
    return label(img, "Log: /log (feasibility, pauses, controller)")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("episode", help="an episode .mcap file")
    p.add_argument("out", help="PNG to write")
    p.add_argument("--at", type=float, default=0.5, help="moment, as a fraction of the episode")
    args = p.parse_args(argv)
    m = read(args.episode)
    samples = [x[0] for x in m["/robot/scene"]]
    t = samples[min(len(samples) - 1, int(args.at * len(samples)))]
    ego = _decode(at(m["/ego/color"], t).data, cv2.IMREAD_COLOR)
    right = np.vstack([label(cv2.resize(ego, (W // 2, H // 2)), "/ego/color"),
                       cv2.resize(depth_panel(m, t), (W // 2, H // 2))])  # fmt: skip
    top = np.hstack([external_panel(m, t), right])
    bottom = np.hstack([plot_panel(m, t, 560, 320), log_panel(m, top.shape[1] - 560, 320)])
    picture = np.vstack([top, bottom])
    cv2.imwrite(args.out, picture)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
