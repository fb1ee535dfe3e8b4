"""View rotation (learning.augment): a camera turned about its optical centre sees the recorded
image warped by K R K^-1, and the TCP poses in its frame are R^T p. The image and the labels
must agree: a point drawn where the pose says it is stays where the turned pose says."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from learning import features
from learning.augment import (
    intrinsics_matrix,
    random_rotations,
    rotate_poses,
    rotate_view,
    view_rotation,
)

HW = (96, 128)
K_NORM = torch.tensor([110.0 / 128, 110.0 / 96, 63.5 / 128, 47.5 / 96])


def project(K: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    x = K @ p
    return x[:2] / x[2]


def blob_at(uv: torch.Tensor) -> torch.Tensor:
    """(3, H, W) image with a Gaussian dot of sigma 1.5 px centred at pixel uv."""
    h, w = HW
    ys, xs = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    g = torch.exp(-((xs - uv[0]) ** 2 + (ys - uv[1]) ** 2) / (2 * 1.5**2))
    return g.expand(3, h, w).clone()


def centroid(img: torch.Tensor) -> torch.Tensor:
    h, w = img.shape[-2:]
    ys, xs = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    m = img[0]
    return torch.stack([(m * xs).sum() / m.sum(), (m * ys).sum() / m.sum()])


def test_rotations_are_proper_and_bounded() -> None:
    R = random_rotations(200, 5.0, torch.Generator().manual_seed(0))
    eye = torch.eye(3).expand(200, 3, 3)
    assert torch.allclose(R @ R.transpose(1, 2), eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(R), torch.ones(200), atol=1e-5)
    angle = torch.rad2deg(torch.arccos(((R.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)))
    assert angle.max() <= 5.0 * 3**0.5 + 1e-3 and angle.max() > 2.0


@pytest.mark.parametrize("seed", range(5))
def test_the_warped_image_shows_a_point_where_its_turned_pose_projects(seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    K = intrinsics_matrix(K_NORM, HW)
    p = torch.tensor([0.06, -0.04, 0.9]) + 0.05 * torch.randn(3, generator=gen)
    R = random_rotations(1, 4.0, gen)[0]
    img = blob_at(project(K, p))
    turned = rotate_view(img[None], K[None], R[None])[0]
    expected = project(K, R.T @ p)
    assert torch.linalg.norm(centroid(turned) - expected) < 0.15  # px
    # and it moved: the check is not passed by leaving the image alone
    assert torch.linalg.norm(expected - project(K, p)) > 1.0


def test_poses_turn_with_the_camera_and_the_rest_stays() -> None:
    gen = torch.Generator().manual_seed(3)
    R = random_rotations(2, 6.0, gen)
    rot = torch.linalg.qr(torch.randn(3, 3, generator=gen))[0]
    raw = torch.zeros(2, 4, features.DIM)
    raw[..., features.Q] = torch.randn(6, generator=gen)
    raw[..., features.POS] = torch.tensor([0.1, -0.05, 0.8])
    raw[..., features.ROT] = torch.cat([rot[:, 0], rot[:, 1]])
    raw[..., features.GRIPPER] = 1.0
    mean = torch.rand(features.DIM, generator=gen)
    std = 0.5 + torch.rand(features.DIM, generator=gen)
    valid = torch.ones(2, features.DIM, dtype=torch.bool)
    valid[1, features.Q] = False  # a hand-only sample: no joints
    x = torch.where(valid[:, None], (raw - mean) / std, torch.zeros_like(raw))
    out = rotate_poses(x, mean, std, valid, R) * std + mean
    for i in range(2):
        Rt = R[i].T
        want = (Rt @ raw[i, 0, features.POS]).expand(4, 3)
        assert torch.allclose(out[i, :, features.POS], want, atol=1e-5)
        c1, c2 = out[i, 0, 9:12], out[i, 0, 12:15]
        assert torch.allclose(c1, Rt @ rot[:, 0], atol=1e-5)
        assert torch.allclose(c2, Rt @ rot[:, 1], atol=1e-5)
        assert torch.allclose(out[i, :, features.GRIPPER], torch.ones(4), atol=1e-5)
    assert torch.allclose(out[0, :, features.Q], raw[0, :, features.Q], atol=1e-5)
    # missing joints stay what normalisation left them: 0
    assert torch.equal(rotate_poses(x, mean, std, valid, R)[1, :, features.Q], torch.zeros(4, 6))


def batch(n: int, views: int, k: torch.Tensor) -> dict[str, torch.Tensor]:
    return {
        "images": torch.rand(n, views, 3, *HW),
        "state": torch.randn(n, features.DIM),
        "actions": torch.randn(n, 5, features.DIM),
        "is_pad": torch.zeros(n, 5, dtype=torch.bool),
        "action_valid": torch.ones(n, features.DIM, dtype=torch.bool),
        "intrinsics": k.expand(n, views, 4).clone(),
    }


def test_view_rotation_turns_labels_with_the_pose_frame_view_only() -> None:
    b = batch(3, 2, K_NORM)
    stats = (torch.zeros(features.DIM), torch.ones(features.DIM))
    gen = torch.Generator().manual_seed(0)
    posed = view_rotation(b, 3.0, 1, stats, stats, gen)
    assert not torch.equal(posed["images"], b["images"])
    assert not torch.allclose(posed["state"][:, features.POS], b["state"][:, features.POS])
    assert torch.equal(posed["state"][:, features.Q], b["state"][:, features.Q])
    base = view_rotation(b, 3.0, None, stats, stats, gen)  # poses in the base frame
    assert torch.equal(base["state"], b["state"]) and torch.equal(base["actions"], b["actions"])
    assert view_rotation(b, 0.0, 1, stats, stats, gen) is b


def test_view_rotation_without_intrinsics_says_what_to_do() -> None:
    b = batch(2, 1, torch.full((4,), float("nan")))
    stats = (torch.zeros(features.DIM), torch.ones(features.DIM))
    with pytest.raises(ValueError, match="armimic process again"):
        view_rotation(b, 3.0, 0, stats, stats)


def test_processed_datasets_carry_normalised_intrinsics(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from core.camera import View
    from learning.processing.episode import normalized_intrinsics

    K = np.array([[300.0, 0, 159.5], [0, 310.0, 119.5], [0, 0, 1]])
    view = View(K, (240, 320), np.eye(4))
    small = normalized_intrinsics(view.resized((96, 128)))
    assert np.allclose(normalized_intrinsics(view), small)
    assert np.allclose(small, [300 / 320, 310 / 240, 159.5 / 320, 119.5 / 240])
