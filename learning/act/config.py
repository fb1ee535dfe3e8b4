"""ACT hyper-parameters and the named presets (``paper``, ``cpu``).

A config is saved inside every checkpoint; a checkpoint only loads into a model of the same config
(see ``learning.checkpoint``), so a checkpoint from another preset fails with a clear error instead
of silently loading half its weights.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from learning.features import ACTION_POSITIONS


class ConfigMismatchError(ValueError):
    """A checkpoint, dataset or model does not match the config it is used with."""


@dataclass(frozen=True)
class ACTConfig:
    """Shape and training hyper-parameters of one ACT policy.

    state_dim / action_dim: sizes of the proprioceptive observation and of one action step
    (independent). chunk_size: actions predicted per query, in dataset steps. n_views: camera
    views (egocentric + external = 2). image_hw: (height, width) [px] the images are resized to.
    backbone_width: channels of the ResNet18 stem (64 = torchvision's ResNet18, 512 features out).
    backbone_norm: ``frozen_bn`` (the paper; meaningful with pretrained weights) or ``group``
    (GroupNorm, trainable; for training the backbone from scratch). backbone_stride: output
    stride of the feature map, 32 (the paper) or 16 (layer4 dilated; for small images).
    view_embedding: add a learned embedding per camera view to the image tokens' positions (the
    paper's sine encoding is the same for a cell of either view, so only the content tells the
    views apart). keypoints: K > 0 adds one token per view holding K spatial soft-argmax
    keypoints of the backbone's stride-8 map (learning.act.keypoints); 0 (the paper): none.
    view_rotation_deg: training augmentation, not architecture: each view's camera turned about
    its optical centre by up to this many degrees per axis, the image warped exactly and the TCP
    poses re-expressed in the turned pose-frame camera (learning.augment.view_rotation); 0: off.
    action_position: ``absolute`` (the paper) or ``relative`` TCP positions in the
    action chunk (offsets from the observed TCP; learning.features.ACTION_POSITIONS); not an
    architecture field, but a checkpoint is only read the way it was trained.
    """

    state_dim: int = 16
    action_dim: int = 16
    chunk_size: int = 100
    n_views: int = 2
    image_hw: tuple[int, int] = (480, 640)
    backbone_width: int = 64
    backbone_norm: str = "frozen_bn"
    backbone_stride: int = 32
    view_embedding: bool = False
    keypoints: int = 0
    action_position: str = "absolute"
    pretrained_backbone: str | None = None
    hidden_dim: int = 512
    dim_feedforward: int = 3200
    nheads: int = 8
    enc_layers: int = 4
    dec_layers: int = 7
    latent_dim: int = 32
    dropout: float = 0.1
    kl_weight: float = 10.0
    lr: float = 5e-5
    lr_backbone: float = 5e-5
    weight_decay: float = 1e-4
    batch_size: int = 32
    steps: int = 50_000
    grad_clip: float = 10.0
    color_jitter: float = 0.2
    view_rotation_deg: float = 0.0

    def __post_init__(self) -> None:
        positive = (
            "state_dim",
            "action_dim",
            "chunk_size",
            "n_views",
            "backbone_width",
            "hidden_dim",
            "dim_feedforward",
            "nheads",
            "enc_layers",
            "dec_layers",
            "latent_dim",
            "batch_size",
            "steps",
        )
        for name in positive:
            if int(getattr(self, name)) < 1:
                raise ValueError(f"ACTConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.hidden_dim % self.nheads:
            raise ValueError(
                f"ACTConfig.hidden_dim ({self.hidden_dim}) must be divisible by nheads "
                f"({self.nheads})"
            )
        if self.backbone_stride not in (16, 32):
            raise ValueError(
                f"ACTConfig.backbone_stride must be 16 or 32, got {self.backbone_stride}"
            )
        if not 0.0 <= self.view_rotation_deg <= 20.0:
            raise ValueError(
                f"ACTConfig.view_rotation_deg must be in [0, 20] degrees, got "
                f"{self.view_rotation_deg}"
            )
        if self.keypoints < 0:
            raise ValueError(f"ACTConfig.keypoints must be >= 0, got {self.keypoints}")
        if self.action_position not in ACTION_POSITIONS:
            raise ValueError(
                f"ACTConfig.action_position must be one of {', '.join(ACTION_POSITIONS)}, "
                f"got {self.action_position!r}"
            )
        if self.backbone_norm not in ("frozen_bn", "group"):
            raise ValueError(
                f"ACTConfig.backbone_norm must be frozen_bn or group, got {self.backbone_norm!r}"
            )
        h, w = self.image_hw
        if h < 32 or w < 32:
            raise ValueError(f"ACTConfig.image_hw must be at least 32x32 px, got {self.image_hw}")

    def replace(self, **changes: Any) -> ACTConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["image_hw"] = list(self.image_hw)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ACTConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigMismatchError(f"unknown ACTConfig field(s): {', '.join(unknown)}")
        data = dict(data)
        if "image_hw" in data:
            data["image_hw"] = tuple(int(v) for v in data["image_hw"])
        return cls(**data)

    def architecture(self) -> dict[str, Any]:
        """The fields that decide parameter shapes (what two checkpoints must share to load)."""
        keys = (
            "state_dim",
            "action_dim",
            "chunk_size",
            "n_views",
            "backbone_width",
            "backbone_norm",
            "backbone_stride",
            "view_embedding",
            "keypoints",
            "hidden_dim",
            "dim_feedforward",
            "nheads",
            "enc_layers",
            "dec_layers",
            "latent_dim",
        )
        return {k: getattr(self, k) for k in keys}


#: The paper's configuration (batch 32, AdamW lr 5e-5, 4 enc / 7 dec, hidden 512, ff 3200).
PAPER = ACTConfig()

#: Small enough to train in minutes on two CPU cores: 96x128 images, a quarter-width ResNet18
#: (GroupNorm, from scratch) at output stride 16 (6x8 feature cells per view: at stride 32 the
#: 3x4 map was too coarse to place a grasp within the gripper's ~2 cm tolerance), hidden 128,
#: 2 encoder / 2 decoder layers. Chunk 40 dataset steps
#: (4 s at 10 Hz = 100 control steps at 25 Hz). lr is higher than the paper's because nothing is
#: pretrained and the run is ~100x shorter. View rotation 3 deg: from 100 mock demos it took
#: pick-place from 42 % to 75 % on 40 unseen rollouts; from 50, no measurable change
#: (docs/experiments.md).
CPU = ACTConfig(
    chunk_size=40,
    image_hw=(96, 128),
    backbone_width=16,
    backbone_norm="group",
    backbone_stride=16,
    view_embedding=True,
    keypoints=32,
    hidden_dim=128,
    dim_feedforward=512,
    nheads=4,
    enc_layers=2,
    dec_layers=2,
    latent_dim=32,
    lr=3e-4,
    lr_backbone=3e-4,
    batch_size=16,
    steps=9000,
    view_rotation_deg=3.0,
)

PRESETS: dict[str, ACTConfig] = {"paper": PAPER, "cpu": CPU}


def preset(name: str) -> ACTConfig:
    """The named preset; raises ValueError listing the valid names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}") from None
