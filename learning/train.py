"""Training loop for ACT: AdamW, linear learning-rate decay, colour jitter, resumable, DDP-ready.

Progress goes to a callback (the CLI prints it; see docs/learning.md for the line format) and to
``RUN/metrics.jsonl``. Under ``torchrun`` (WORLD_SIZE > 1) every rank trains on its own random
batches with gradients averaged by DistributedDataParallel; rank 0 logs and saves.

Data path: a dataset whose decoded frames fit ``TrainOptions.cache_mb`` is decoded once into
memory; a larger one is read by DataLoader workers that prefetch the next batches while a step
runs. The batch of step s is drawn from a generator seeded by (seed, rank, s), so a resumed run
draws the batches an uninterrupted one would, whatever the workers had prefetched. Each progress
record says which share of the wall time the loop spent waiting for a batch (``data_wait``).
On CUDA the batches come from pinned memory with non-blocking copies.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from learning.act import ACT, ACTConfig, ConfigMismatchError, act_loss
from learning.act.speed import autocast, for_device, to_device
from learning.augment import color_jitter, view_rotation
from learning.checkpoint import (
    STATE_FILE,
    DataInfo,
    load_train_state,
    load_weights,
    pose_tuple,
    read_config,
    save_model,
    save_train_state,
)
from learning.dataset import ChunkDataset


@dataclass(frozen=True)
class TrainProgress:
    """One progress record: optimiser step done of total_steps; loss = l1 + kl weight x kl;
    lr of the main group; it_s: steps per second since the start [1/s]; eta_s, elapsed_s [s];
    data_wait: share of the wall time since the previous record spent waiting for a batch
    (0..1). ``to_dict`` is the line format of metrics.jsonl and ``armimic train --json``."""

    step: int
    total_steps: int
    loss: float
    l1: float
    kl: float
    lr: float
    it_s: float
    eta_s: float
    elapsed_s: float
    data_wait: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class TrainResult:
    """A finished training call: the run folder, steps done, the last logged loss (NaN when
    nothing was logged), the wall time of this call [s] and the recorded episodes per modality
    the dataset holds (``modality_counts``)."""

    run: Path
    steps_done: int
    final_loss: float
    seconds: float
    modalities: dict[str, int]

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "run": str(self.run)}


Progress = Callable[[TrainProgress], None]


def modality_counts(manifest: dict[str, Any]) -> dict[str, int]:
    """Recorded episodes per modality in a dataset's manifest: its source episodes (a recording
    split at its pauses counts once), else its stored segments (older datasets)."""
    rows = manifest.get("source_episodes") or manifest["episodes"]
    return dict(sorted(Counter(str(r["modality"]) for r in rows).items()))


def episode_tasks(manifest: dict[str, Any]) -> tuple[str, ...]:
    """The tasks of a dataset's episodes (as ``modality_counts``), sorted; empty when unknown."""
    rows = manifest.get("source_episodes") or manifest["episodes"]
    return tuple(sorted({str(r["task"]) for r in rows if r.get("task")}))


@dataclass(frozen=True)
class TrainOptions:
    """dataset: processed dataset folder; out: run folder; steps: total optimiser steps (None:
    the preset's); log_every / save_every in steps; device: 'auto', 'cuda', 'mps' or 'cpu'.
    precision: 'auto' (bf16 autocast on CUDA and on CPUs with native bfloat16), 'fp32', 'bf16';
    compile: torch.compile the model; cache_mb: memory for decoded frames [MiB] (a dataset that
    fits is decoded once); workers: DataLoader processes decoding JPEGs when it does not fit
    (None: 2, 0: in the training process)."""

    dataset: Path
    out: Path
    config: ACTConfig
    steps: int | None = None
    resume: bool = False
    seed: int = 0
    device: str = "auto"
    log_every: int = 10
    save_every: int = 500
    precision: str = "auto"
    compile: bool = False
    cache_mb: int = 2048
    workers: int | None = None


def pick_device(name: str = "auto") -> torch.device:
    """'auto' -> cuda if available, else mps, else cpu; 'cuda' is this rank's GPU under DDP.

    Raises ValueError when 'cuda' is asked for and torch sees no GPU."""
    local = int(os.environ.get("LOCAL_RANK", 0))
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(
            f"device {name!r}: torch {torch.__version__} sees no CUDA GPU"
            + ("" if torch.version.cuda else " (a CPU-only build)")
        )
    if name == "cuda":
        return torch.device("cuda", local)
    if name != "auto":
        return torch.device(name)
    if torch.cuda.is_available():
        return torch.device("cuda", local)
    if getattr(torch.backends, "mps", None) and torch.backends.mps.is_available():
        return torch.device("mps")
    return torch.device("cpu")


def _optimizer(model: torch.nn.Module, c: ACTConfig) -> torch.optim.AdamW:
    backbone = [
        p for n, p in model.named_parameters() if n.startswith("backbone.") and p.requires_grad
    ]
    rest = [
        p for n, p in model.named_parameters() if not n.startswith("backbone.") and p.requires_grad
    ]
    groups = [
        {"params": rest, "lr": c.lr, "base_lr": c.lr},
        {"params": backbone, "lr": c.lr_backbone, "base_lr": c.lr_backbone},
    ]
    return torch.optim.AdamW(groups, lr=c.lr, weight_decay=c.weight_decay)


def set_lr(optimizer: torch.optim.Optimizer, step: int, total: int) -> float:
    """Linear decay from each group's base_lr at step 0 to 0 at ``total``; returns the main lr."""
    scale = max(0.0, 1.0 - step / total)
    for g in optimizer.param_groups:
        g["lr"] = g["base_lr"] * scale
    return float(optimizer.param_groups[0]["lr"])


class StepBatches(torch.utils.data.Dataset[dict[str, torch.Tensor]]):
    """Item s: the batch of optimiser step s, drawn from a generator seeded by (seed, rank, s)."""

    def __init__(self, data: ChunkDataset, batch: int, seed: int, rank: int) -> None:
        self.data, self.batch, self.seed, self.rank = data, batch, seed, rank

    def __getitem__(self, step: int) -> dict[str, torch.Tensor]:
        gen = torch.Generator().manual_seed((self.seed * 1_000_003 + self.rank) * 1_000_003 + step)
        idx = torch.randint(len(self.data), (self.batch,), generator=gen).tolist()
        items = [self.data[i] for i in idx]
        return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def batches(
    data: StepBatches, start: int, stop: int, workers: int, pin: bool
) -> Iterator[dict[str, torch.Tensor]]:
    """The batches of steps start..stop-1 in order: read in the calling process (workers = 0)
    or by ``workers`` DataLoader processes, each prefetching two batches; pinned when ``pin``."""
    if workers == 0:
        for s in range(start, stop):
            b = data[s]
            yield {k: v.pin_memory() for k, v in b.items()} if pin else b
        return
    loader = torch.utils.data.DataLoader(
        data,
        batch_size=None,
        sampler=range(start, stop),
        num_workers=workers,
        prefetch_factor=2,
        pin_memory=pin,
    )
    yield from loader


def _distributed(device: torch.device) -> tuple[int, int]:
    """(rank, world size); joins the process group under torchrun (nccl on CUDA, else gloo)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return (dist.get_rank() if world > 1 else 0), world


def wrap_ddp(model: ACT, device: torch.device) -> torch.nn.Module:
    """The model under DistributedDataParallel (gradients averaged over the ranks in backward);
    call the wrapper, not the model, so that its forward prepares the reduction."""
    ids = [device.index] if device.type == "cuda" else None
    return torch.nn.parallel.DistributedDataParallel(model, device_ids=ids)


def train(opts: TrainOptions, progress: Progress | None = None) -> TrainResult:
    """Train (or resume) a run; returns what was done."""
    device = pick_device(opts.device)
    rank, world = _distributed(device)
    c = opts.config if opts.steps is None else opts.config.replace(steps=opts.steps)
    out = Path(opts.out)
    if opts.resume:
        saved = read_config(out)
        # the views come from the dataset (checked below), not from the preset
        if saved.architecture() != c.replace(n_views=saved.n_views).architecture():
            raise ConfigMismatchError(f"--resume: {out} was trained with another config")
        c = saved.replace(steps=c.steps)  # its training settings too (view rotation, jitter)
    elif (out / STATE_FILE).exists():
        raise FileExistsError(f"{out} already holds a run; pass --resume or choose another --out")
    data = ChunkDataset(
        opts.dataset,
        c.chunk_size,
        c.image_hw,
        action_position=c.action_position,
        cache_bytes=opts.cache_mb * 2**20,
    )
    cam = data.T_base_cam
    info = DataInfo(
        data.stats,
        data.rate_hz,
        data.stored_hw,
        data.joint_actions,
        data.start_q,
        None if cam is None else tuple(tuple(float(v) for v in r) for r in cam),
        data.pose_frame,
        data.gripper_feature,
        data.views,
        {v: pose_tuple(T) for v, T in data.view_poses.items()},
        episode_tasks(data.manifest),
        None if data.start_pose is None else pose_tuple(data.start_pose),
    )
    if c.n_views != len(data.views):  # the dataset's views decide (learning.dataset)
        if opts.resume:
            raise ConfigMismatchError(f"--resume: {out} has {c.n_views} views, {opts.dataset} "
                                      f"has {list(data.views)}")  # fmt: skip
        c = c.replace(n_views=len(data.views))
    if data.pose_frame == "camera" and cam is None:
        raise ConfigMismatchError(f"{opts.dataset}: poses in the camera frame but no camera pose")
    # the camera whose frame the TCP poses are in: view rotation turns them with its image
    label_view = (data.views.index("ext")
                  if data.pose_frame == "camera" and "ext" in data.views else None)  # fmt: skip
    state_stats, action_stats = (
        (torch.as_tensor(n.mean, dtype=torch.float32, device=device),
         torch.as_tensor(n.std, dtype=torch.float32, device=device))
        for n in (data.stats.state, data.stats.action)
    )  # fmt: skip
    if c.view_rotation_deg > 0 and not np.isfinite(np.stack(data.intrinsics)).all():
        raise ConfigMismatchError(
            f"{opts.dataset}: view rotation needs each view's intrinsics, and this dataset was "
            "processed before they were recorded: run armimic process again (or train with "
            "--view-rotation 0)"
        )
    gen = torch.Generator().manual_seed(opts.seed + rank)
    torch.manual_seed(opts.seed)
    speed = for_device(device, opts.precision, opts.compile)
    model = ACT(c, speed).to(device)
    optimizer = _optimizer(model, c)
    start = 0
    if opts.resume:
        load_weights(model, out)
        start = load_train_state(out, optimizer, gen)
    net: torch.nn.Module = wrap_ddp(model, device) if world > 1 else model
    out.mkdir(parents=True, exist_ok=True)
    if rank == 0:
        (out / "config.json").write_text(json.dumps(c.to_dict(), indent=1))
    metrics = (out / "metrics.jsonl").open("a") if rank == 0 else None
    model.train()
    t0 = time.monotonic()
    workers = (2 if opts.workers is None else opts.workers) if not data.cached else 0
    source = batches(
        StepBatches(data, c.batch_size, opts.seed, rank), start, c.steps, workers,
        device.type == "cuda",
    )  # fmt: skip
    waited, since = 0.0, t0
    last: TrainProgress | None = None
    for step in range(start, c.steps):
        lr = set_lr(optimizer, step, c.steps)
        t_wait = time.monotonic()
        b = to_device(next(source), device)
        waited += time.monotonic() - t_wait
        b = view_rotation(b, c.view_rotation_deg, label_view, state_stats, action_stats, gen)
        images = color_jitter(b["images"], c.color_jitter, gen)
        with autocast(speed, device):
            losses = act_loss(
                net, c, images, b["state"], b["actions"], b["is_pad"], b["action_valid"]
            )
        if not torch.isfinite(losses.total):
            raise FloatingPointError(f"step {step}: loss is {losses.total.item()}; stopping")
        optimizer.zero_grad(set_to_none=True)
        losses.total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), c.grad_clip)
        optimizer.step()
        done = step + 1
        if rank == 0 and (done % opts.log_every == 0 or done == c.steps):
            now = time.monotonic()
            rate = (done - start) / max(now - t0, 1e-9)
            last = TrainProgress(
                done, c.steps, losses.total.item(), losses.l1.item(), losses.kl.item(), lr,
                rate, (c.steps - done) / rate, now - t0, waited / max(now - since, 1e-9),
            )  # fmt: skip
            waited, since = 0.0, now
            assert metrics is not None
            metrics.write(json.dumps(last.to_dict()) + "\n")
            metrics.flush()
            if progress:
                progress(last)
        if rank == 0 and (done % opts.save_every == 0 or done == c.steps):
            save_model(out, model, info, done)
            save_train_state(out, optimizer, done, gen)
    if metrics:
        metrics.close()
    if world > 1:
        dist.destroy_process_group()
    return TrainResult(out, c.steps, math.nan if last is None else last.loss, time.monotonic() - t0,
                       modality_counts(data.manifest))  # fmt: skip
