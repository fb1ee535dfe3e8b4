"""ACT model: shapes, the last decoder layer's output, the masked L1, KL, backbone weights."""

from __future__ import annotations

import math

import pytest
import torch

from learning.act import (
    ACT,
    ACTConfig,
    ConfigMismatchError,
    kl_to_standard_normal,
    masked_l1,
    preset,
)
from learning.act.backbone import ResNet18, load_pretrained
from learning.act.position import sine_position_1d, sine_position_2d

torch.set_num_threads(1)

TINY = preset("cpu").replace(
    image_hw=(64, 64),
    chunk_size=6,
    backbone_width=8,
    hidden_dim=32,
    dim_feedforward=64,
    nheads=4,
    enc_layers=1,
    dec_layers=3,
    state_dim=5,
    action_dim=7,
)


def batch(c: ACTConfig, b: int = 2) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return {
        "images": torch.rand(b, c.n_views, 3, *c.image_hw, generator=g),
        "state": torch.randn(b, c.state_dim, generator=g),
        "actions": torch.randn(b, c.chunk_size, c.action_dim, generator=g),
        "is_pad": torch.zeros(b, c.chunk_size, dtype=torch.bool),
        "action_valid": torch.ones(b, c.action_dim, dtype=torch.bool),
    }


def test_presets_match_the_paper_and_state_action_dims_are_independent() -> None:
    p = preset("paper")
    assert (p.enc_layers, p.dec_layers, p.hidden_dim, p.dim_feedforward, p.nheads) == (
        4,
        7,
        512,
        3200,
        8,
    )
    assert (p.latent_dim, p.kl_weight, p.lr, p.batch_size) == (32, 10.0, 5e-5, 32)
    model = ACT(TINY).eval()
    b = batch(TINY)
    pred, mu, _logvar = model(b["images"], b["state"])
    assert pred.shape == (2, TINY.chunk_size, TINY.action_dim) and mu is None
    with pytest.raises(ValueError, match="unknown preset"):
        preset("huge")


def test_every_decoder_layer_gets_gradient() -> None:
    """The output is the LAST decoder layer's; with the public code's [0] the others get none."""
    model = ACT(TINY)
    b = batch(TINY)
    model.loss(**b).total.backward()
    for i, layer in enumerate(model.decoder.layers):
        g = layer.ffn[0].weight.grad
        assert g is not None and g.abs().sum() > 0, f"decoder layer {i} got no gradient"


def test_masked_l1_averages_over_valid_entries_only() -> None:
    pred = torch.zeros(1, 3, 2)
    target = torch.tensor([[[1.0, 10.0], [2.0, 20.0], [100.0, 100.0]]])
    is_pad = torch.tensor([[False, False, True]])
    valid = torch.tensor([[True, False]])
    assert masked_l1(pred, target, is_pad, valid).item() == pytest.approx(1.5)
    nothing = masked_l1(pred, target, torch.ones(1, 3, dtype=torch.bool), valid)
    assert nothing.item() == 0.0


def test_padding_and_unavailable_dims_do_not_change_the_loss() -> None:
    torch.manual_seed(0)
    model = ACT(TINY).eval()  # eval: no dropout; the CVAE sample is still random, so fix z
    b = batch(TINY)
    b["is_pad"][:, -2:] = True
    b["action_valid"][:, :3] = False
    torch.manual_seed(1)
    l1 = model.loss(**b).l1
    b2 = {**b, "actions": b["actions"].clone()}
    b2["actions"][:, :, :3] = 1e3  # unavailable dims
    torch.manual_seed(1)
    l1_b = model.loss(**b2).l1
    assert l1.item() == pytest.approx(l1_b.item(), rel=1e-5)


def test_kl_matches_closed_form() -> None:
    mu = torch.tensor([[0.5, -1.0]])
    logvar = torch.tensor([[0.0, math.log(4.0)]])
    expected = 0.5 * ((0.25 + 1 - 1 - 0) + (1.0 + 4.0 - 1 - math.log(4.0)))
    assert kl_to_standard_normal(mu, logvar).item() == pytest.approx(expected)


def test_sine_encodings() -> None:
    pe = sine_position_2d(3, 4, 16)
    assert pe.shape == (16, 3, 4)
    assert torch.allclose(pe[:8, :, 0], pe[:8, :, 3])  # y half constant along x
    assert not torch.allclose(pe[8:, 0, 0], pe[8:, 0, 1])
    t = sine_position_1d(5, 8)
    assert t[0, 0] == 0 and t[0, 1] == 1 and t.shape == (5, 8)


def test_bad_inputs_raise_clear_errors() -> None:
    model = ACT(TINY)
    b = batch(TINY)
    with pytest.raises(ValueError, match="images must be"):
        model(b["images"][:, :1], b["state"])
    with pytest.raises(ValueError, match="state must be"):
        model(b["images"], b["state"][:, :2])
    with pytest.raises(ValueError, match="divisible"):
        TINY.replace(hidden_dim=30)
    with pytest.raises(ConfigMismatchError, match="unknown"):
        ACTConfig.from_dict({"hidden": 3})


def test_pretrained_weights_load_from_a_torchvision_layout_file(tmp_path) -> None:
    src = ResNet18(64, "frozen_bn")
    state = {k: torch.randn_like(v) for k, v in src.state_dict().items()}
    state["fc.weight"] = torch.zeros(1000, 512)
    state["bn1.num_batches_tracked"] = torch.tensor(7)
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    dst = ResNet18(64, "frozen_bn")
    load_pretrained(dst, path)
    assert torch.equal(dst.layer3[0].downsample[0].weight, state["layer3.0.downsample.0.weight"])
    assert torch.equal(dst.bn1.running_var, state["bn1.running_var"])
    with pytest.raises(ValueError, match="shape"):
        load_pretrained(ResNet18(32, "frozen_bn"), path)
    del state["layer4.1.conv2.weight"]
    torch.save(state, path)
    with pytest.raises(ValueError, match="missing"):
        load_pretrained(ResNet18(64, "frozen_bn"), path)


def test_view_embedding_tells_the_views_apart_and_old_configs_have_none() -> None:
    c = TINY.replace(view_embedding=True, keypoints=0)
    model = ACT(c).eval()
    _, pos = model.image_tokens(batch(c)["images"])
    plain = ACT(c.replace(view_embedding=False)).eval()
    _, pos0 = plain.image_tokens(batch(c)["images"])
    h = w = 64 // c.backbone_stride
    p, p0 = pos.view(h, 2, w, -1), pos0.view(h, 2, w, -1)
    assert torch.equal(p0[:, 0], p0[:, 1])  # the paper's encoding: same cell, same position
    assert not torch.allclose(p[:, 0], p[:, 1])
    assert torch.allclose(p[:, 0] - p0[:, 0], model.view_embed.weight[0].expand_as(p[:, 0]))
    new_fields = ("view_embedding", "keypoints", "action_position")
    old = {k: v for k, v in TINY.to_dict().items() if k not in new_fields}
    restored = ACTConfig.from_dict(old)
    assert not restored.view_embedding and restored.action_position == "absolute"
    assert restored.keypoints == 0 and ACT(restored).keypoint_head is None
    with pytest.raises(ValueError, match="action_position"):
        TINY.replace(action_position="delta")


def test_soft_argmax_finds_the_peak_and_keypoint_tokens_follow_it() -> None:
    from learning.act.keypoints import spatial_soft_argmax

    maps = torch.zeros(1, 2, 5, 9)
    maps[0, 0, 4, 2] = 50.0  # a sharp peak at row 4 (last), column 2
    xy = spatial_soft_argmax(maps)
    assert torch.allclose(xy[0, 0], torch.tensor([-1.0 + 2 * 2 / 8, 1.0]), atol=1e-4)
    assert torch.allclose(xy[0, 1], torch.zeros(2), atol=1e-6)  # flat map: the centre
    half = torch.zeros(1, 1, 1, 3)
    half[0, 0, 0, :2] = 30.0  # two equal peaks: half-way between them (sub-cell)
    assert torch.allclose(spatial_soft_argmax(half)[0, 0, 0], torch.tensor(-0.5), atol=1e-4)
    # a high temperature flattens the distribution towards the centre
    hot = spatial_soft_argmax(maps, torch.tensor([5.0, 0.0]))
    assert hot[0, 0].abs().max() < 0.1
    c = TINY.replace(keypoints=4)
    model = ACT(c).eval()
    b = batch(c)
    tokens, pos = model.image_tokens(b["images"])
    h = w = 64 // c.backbone_stride
    assert tokens.shape[1] == pos.shape[1] == 2 * h * w + 2  # one keypoint token per view
    moved = b["images"].clone()
    moved[:, 1] = torch.roll(moved[:, 1], shifts=8, dims=-1)
    again, _ = model.image_tokens(moved)
    assert torch.allclose(again[:, -2], tokens[:, -2])  # the first view's token is unchanged
    assert not torch.allclose(again[:, -1], tokens[:, -1], atol=1e-4)
