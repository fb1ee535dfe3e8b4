"""The ACT policy: config and presets, ResNet18 backbone, transformer, the CVAE model."""

from learning.act.config import PRESETS, ACTConfig, ConfigMismatchError, preset
from learning.act.model import ACT, ACTLoss, act_loss, kl_to_standard_normal, masked_l1

__all__ = [
    "ACT",
    "PRESETS",
    "ACTConfig",
    "ACTLoss",
    "ConfigMismatchError",
    "act_loss",
    "kl_to_standard_normal",
    "masked_l1",
    "preset",
]
