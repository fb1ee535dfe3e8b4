"""Feature statistics as LeRobot stores them (``meta/stats.json`` and ``stats/...`` columns of
the episodes table): min, max, mean, std, count and the quantiles q01, q10, q50, q90, q99.

Follows ``lerobot.datasets.compute_stats`` (v0.4.4): vectors (N, D) reduce over frames to (D,),
scalars (N,) to (1,), images per channel to (3, 1, 1) in [0, 1]; episodes are combined with
``aggregate_feature_stats``' rule (count-weighted means and quantiles, pooled variance). Per-episode
quantiles here are exact (LeRobot approximates them from histograms).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)

Stats = dict[str, NDArray[Any]]


def _reduce(x: NDArray[np.float64], shape: tuple[int, ...]) -> Stats:
    """Stats over axis 0 of ``x`` (N, K), each reshaped to ``shape``."""
    out = {
        "min": x.min(0),
        "max": x.max(0),
        "mean": x.mean(0),
        "std": x.std(0),
        **dict(zip(QUANTILE_KEYS, np.quantile(x, QUANTILES, axis=0), strict=True)),
    }
    stats = {k: np.asarray(v, np.float64).reshape(shape) for k, v in out.items()}
    stats["count"] = np.array([len(x)], np.int64)
    return stats


def vector_stats(values: NDArray[np.generic]) -> Stats:
    """Stats of one numeric feature over an episode's frames: ``values`` (N,) or (N, D)."""
    x = np.asarray(values, np.float64)
    if x.ndim == 1:
        return _reduce(x[:, None], (1,))
    return _reduce(x, (x.shape[1],))


def image_stats(frames: NDArray[np.uint8]) -> Stats:
    """Per-channel stats of (N, H, W, 3) uint8 RGB frames, in [0, 1], shaped (3, 1, 1)."""
    pixels = frames.reshape(-1, frames.shape[-1]).astype(np.float64) / 255.0
    stats = _reduce(pixels, (frames.shape[-1], 1, 1))
    stats["count"] = np.array([len(frames)], np.int64)
    return stats


def aggregate(episodes: list[Stats]) -> Stats:
    """One feature's stats over several episodes (LeRobot's ``aggregate_feature_stats``)."""
    counts = np.array([s["count"][0] for s in episodes])
    n = counts.sum()
    shape = episodes[0]["mean"].shape
    w = counts.reshape((-1,) + (1,) * len(shape)) / n
    mean = (np.stack([s["mean"] for s in episodes]) * w).sum(0)
    var = (np.stack([s["std"] ** 2 + (s["mean"] - mean) ** 2 for s in episodes]) * w).sum(0)
    out: Stats = {
        "min": np.min(np.stack([s["min"] for s in episodes]), 0),
        "max": np.max(np.stack([s["max"] for s in episodes]), 0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([n], np.int64),
    }
    for q in QUANTILE_KEYS:
        out[q] = (np.stack([s[q] for s in episodes]) * w).sum(0)
    return out
