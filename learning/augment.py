"""Image-batch augmentations (torch only): colour jitter (brightness, contrast, saturation per
image) and view rotation (each camera turned about its optical centre, the poses following)."""

from __future__ import annotations

import math

import torch
from torch import Tensor
from torch.nn import functional

from learning import features


def color_jitter(
    images: Tensor, strength: float, generator: torch.Generator | None = None
) -> Tensor:
    """Jitter (..., 3, H, W) RGB in [0, 1]; factors per image in [1-s, 1+s]."""
    if strength <= 0:
        return images
    shape = images.shape
    x = images.reshape(-1, 3, *shape[-2:])
    n = x.shape[0]

    def factor() -> Tensor:
        u = torch.rand(n, 1, 1, 1, generator=generator).to(x)
        return 1.0 + strength * (2.0 * u - 1.0)

    x = x * factor()
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * factor() + mean
    gray = 0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3]
    x = (x - gray) * factor() + gray
    return x.clamp_(0.0, 1.0).reshape(shape)


# --- view rotation: a camera turned about its optical centre -------------------------------------
#
# Turning a pinhole camera about its optical centre changes no parallax: the image it would see is
# the recorded one warped by the homography K R K^-1, exactly (DrQ-style random shifts are its
# small-angle approximation, but they keep the labels, and here the labels are TCP poses in the
# camera's frame: a shifted image with the same pose teaches the policy that the block's place in
# the image does not matter). So the image is warped and the poses expressed in the turned frame.
#
# Convention: R (B, 3, 3) is the turned camera's orientation in the recorded camera's frame.
# A point p in the recorded frame is R^T p in the turned one; the turned camera's pixel x sees
# the recorded camera's pixel K R K^-1 x.


def random_rotations(n: int, max_deg: float, generator: torch.Generator | None = None) -> Tensor:
    """n rotations (n, 3, 3) float32: rotation vectors with each component uniform in
    [-max_deg, max_deg] degrees (pan, tilt and roll of the camera)."""
    u = torch.rand(n, 3, generator=generator) * 2.0 - 1.0
    v = u * math.radians(max_deg)
    theta = v.norm(dim=1, keepdim=True).clamp_min(1e-12)
    k = v / theta
    zero = torch.zeros(n)
    kx = torch.stack(
        [zero, -k[:, 2], k[:, 1], k[:, 2], zero, -k[:, 0], -k[:, 1], k[:, 0], zero], dim=1
    ).reshape(n, 3, 3)
    s, c = torch.sin(theta)[:, :, None], torch.cos(theta)[:, :, None]
    return torch.eye(3).expand(n, 3, 3) + s * kx + (1.0 - c) * (kx @ kx)


def intrinsics_matrix(k_norm: Tensor, hw: tuple[int, int]) -> Tensor:
    """(..., 4) normalised (fx/W, fy/H, cx/W, cy/H) -> (..., 3, 3) K at image size hw."""
    h, w = hw
    fx, fy, cx, cy = (k_norm[..., 0] * w, k_norm[..., 1] * h, k_norm[..., 2] * w,
                      k_norm[..., 3] * h)  # fmt: skip
    zero, one = torch.zeros_like(fx), torch.ones_like(fx)
    rows = [fx, zero, cx, zero, fy, cy, zero, zero, one]
    return torch.stack(rows, dim=-1).reshape(*k_norm.shape[:-1], 3, 3)


def rotate_view(images: Tensor, K: Tensor, R: Tensor) -> Tensor:
    """(B, 3, H, W) images as the cameras K (B, 3, 3) turned by R (B, 3, 3) would see them;
    pixels from outside the recorded image are black (as masked pixels are)."""
    b, _, h, w = images.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=images.dtype),
                            torch.arange(w, dtype=images.dtype), indexing="ij")  # fmt: skip
    pix = torch.stack([xs, ys, torch.ones_like(xs)], dim=-1).reshape(1, -1, 3)  # (1, HW, 3)
    H = K @ R @ torch.linalg.inv(K)  # (B, 3, 3): turned pixel -> recorded pixel
    src = pix.to(images) @ H.transpose(1, 2).to(images)
    z = src[..., 2:].clamp_min(1e-6)
    uv = src[..., :2] / z
    # pixel centres at integers (OpenCV); grid_sample(align_corners=False) puts -1 at u = -0.5
    grid = torch.stack([(2.0 * uv[..., 0] + 1.0) / w - 1.0, (2.0 * uv[..., 1] + 1.0) / h - 1.0],
                       dim=-1).reshape(b, h, w, 2)  # fmt: skip
    return functional.grid_sample(
        images, grid, mode="bilinear", padding_mode="zeros", align_corners=False
    )


def rotate_poses(x: Tensor, mean: Tensor, std: Tensor, valid: Tensor, R: Tensor) -> Tensor:
    """Normalised step vectors x (B, ..., 16) with their TCP poses re-expressed in the turned
    camera frame (p -> R^T p, both rotation columns likewise); joints and gripper are untouched.
    Entries not ``valid`` (B, 16) stay 0, as normalisation leaves missing dims."""
    lead = x.shape[1:-1]
    raw = x * std + mean
    Rt = R.transpose(1, 2).reshape(R.shape[0], *([1] * len(lead)), 3, 3).to(x)
    out = raw.clone()
    for sl in (features.POS, slice(features.ROT.start, features.ROT.start + 3),
               slice(features.ROT.start + 3, features.ROT.stop)):  # fmt: skip
        out[..., sl] = (Rt @ raw[..., sl].unsqueeze(-1)).squeeze(-1)
    norm = (out - mean) / std
    mask = valid.reshape(valid.shape[0], *([1] * len(lead)), valid.shape[-1])
    return torch.where(mask, norm, torch.zeros_like(norm))


def view_rotation(
    batch: dict[str, Tensor],
    max_deg: float,
    label_view: int | None,
    state_stats: tuple[Tensor, Tensor],
    action_stats: tuple[Tensor, Tensor],
    generator: torch.Generator | None = None,
) -> dict[str, Tensor]:
    """A training batch (learning.dataset.ChunkDataset items, stacked) with every view's camera
    turned by its own random rotation of up to ``max_deg`` per axis; the TCP poses (state and
    actions) follow the rotation of view ``label_view``, the camera whose frame they are in
    (None: poses in the base frame, which no camera turn changes). Needs the items' intrinsics;
    raises ValueError naming the views that have none."""
    if max_deg <= 0:
        return batch
    images, k_norm = batch["images"], batch["intrinsics"]
    b, v, _, h, w = images.shape
    if not torch.isfinite(k_norm).all():
        raise ValueError("view rotation needs each view's intrinsics, and this dataset has none "
                         "for some episodes (processed before they were recorded): run "
                         "armimic process again")  # fmt: skip
    R = random_rotations(b * v, max_deg, generator).to(images.device).reshape(b, v, 3, 3)
    K = intrinsics_matrix(k_norm.float(), (h, w))
    turned = rotate_view(images.reshape(b * v, 3, h, w), K.reshape(b * v, 3, 3),
                         R.reshape(b * v, 3, 3)).reshape(images.shape)  # fmt: skip
    out = dict(batch, images=turned)
    if label_view is not None:
        Rl = R[:, label_view]
        valid = batch["action_valid"]
        out["state"] = rotate_poses(batch["state"], *state_stats, valid, Rl)
        out["actions"] = rotate_poses(batch["actions"], *action_stats, valid, Rl)
    return out
