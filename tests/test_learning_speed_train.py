"""The training data path (decoded-frame cache, prefetching workers, per-step batches, the
data-wait share) and the GPU path's pieces that run on a CPU (device errors, bf16 autocast,
DDP over gloo)."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from console.cli import main
from learning.act import ACT, act_loss, preset
from learning.dataset import ChunkDataset, write_dataset
from learning.synthetic import synthetic_episode
from learning.train import StepBatches, TrainOptions, batches, pick_device, train, wrap_ddp

torch.set_num_threads(1)

TINY = preset("cpu").replace(
    image_hw=(32, 32), chunk_size=4, backbone_width=8, hidden_dim=32, dim_feedforward=64,
    nheads=4, enc_layers=1, dec_layers=1, keypoints=0, batch_size=2,
    view_rotation_deg=0.0,  # synthetic images are no camera's: no intrinsics to turn them by
)  # fmt: skip


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("ds") / "ds"
    eps = [synthetic_episode(f"e{i}", steps=12, hw=(48, 64), seed=i) for i in range(2)]
    write_dataset(root, eps, 10.0)
    return root


def same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    """Equal items or batches; intrinsics are NaN (unknown) in synthetic episodes."""
    return a.keys() == b.keys() and all(
        a[n].shape == b[n].shape and bool(((a[n] == b[n]) | (a[n].isnan() & b[n].isnan())).all())
        if a[n].is_floating_point() else torch.equal(a[n], b[n])
        for n in a
    )  # fmt: skip


def test_decoded_frames_are_cached_when_they_fit_and_give_the_same_items(dataset: Path) -> None:
    plain = ChunkDataset(dataset, 4, (32, 32))
    cached = ChunkDataset(dataset, 4, (32, 32), cache_bytes=2**30)
    tight = ChunkDataset(dataset, 4, (32, 32), cache_bytes=1000)
    assert cached.cached and not plain.cached and not tight.cached
    for k in (0, len(plain) // 2, len(plain) - 1):
        a, b = plain[k], cached[k]
        assert same(a, b)


def test_batches_depend_on_the_step_only_in_order_with_workers(dataset: Path) -> None:
    data = StepBatches(ChunkDataset(dataset, 4, (32, 32)), 3, seed=5, rank=0)
    inline = list(batches(data, 2, 6, workers=0, pin=False))
    prefetched = list(batches(data, 2, 6, workers=2, pin=False))
    resumed = list(batches(data, 4, 6, workers=0, pin=False))  # a run resumed at step 4
    assert len(inline) == len(prefetched) == 4
    for a, b in zip(inline, prefetched, strict=True):
        assert same(a, b)
    assert same(inline[2], resumed[0])
    other_rank = StepBatches(data.data, 3, seed=5, rank=1)[2]
    assert not torch.equal(other_rank["state"], inline[0]["state"])


@pytest.mark.parametrize(("cache_mb", "workers"), [(64, None), (0, 1)])
def test_train_reports_the_share_of_time_spent_waiting_for_data(
    dataset: Path, tmp_path: Path, cache_mb: int, workers: int | None
) -> None:
    seen = []
    opts = TrainOptions(
        dataset, tmp_path / "run", TINY, steps=3, log_every=1, cache_mb=cache_mb, workers=workers
    )
    train(opts, seen.append)
    assert [p.step for p in seen] == [1, 2, 3]
    assert all(0.0 <= p.data_wait <= 1.0 for p in seen)


def test_bf16_training_steps_run_and_stay_finite(dataset: Path, tmp_path: Path) -> None:
    opts = TrainOptions(dataset, tmp_path / "run", TINY, steps=2, log_every=1, precision="bf16")
    result = train(opts)
    assert result.steps_done == 2 and torch.isfinite(torch.tensor(result.final_loss))


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is visible")
def test_device_cuda_without_a_gpu_is_a_clear_error(dataset: Path, tmp_path: Path, capsys) -> None:
    with pytest.raises(ValueError, match="sees no CUDA GPU"):
        pick_device("cuda")
    rc = main(
        ["train", "--dataset", str(dataset), "--out", str(tmp_path / "r"), "--device", "cuda"]
    )
    err = capsys.readouterr().err
    assert rc == 2 and "no CUDA GPU" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _batch(seed: int) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    c = TINY
    return {
        "images": torch.rand(2, c.n_views, 3, *c.image_hw, generator=g),
        "state": torch.randn(2, c.state_dim, generator=g),
        "actions": torch.randn(2, c.chunk_size, c.action_dim, generator=g),
        "is_pad": torch.zeros(2, c.chunk_size, dtype=torch.bool),
        "action_valid": torch.ones(2, c.action_dim, dtype=torch.bool),
    }


def _grads(model: ACT, b: dict[str, torch.Tensor], noise_seed: int, ddp: bool) -> torch.Tensor:
    net = wrap_ddp(model, torch.device("cpu")) if ddp else model
    model.zero_grad()
    torch.manual_seed(noise_seed)  # the CVAE's sample
    act_loss(net, TINY, **b).total.backward()
    return torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None])


def _ddp_rank(rank: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = ACT(TINY).eval()  # eval: no dropout, so the single-process reference is exact
    reference = ACT(TINY).eval()
    reference.load_state_dict(model.state_dict())
    g = _grads(model, _batch(rank), 10 + rank, ddp=True)
    mean = (_grads(reference, _batch(0), 10, False) + _grads(reference, _batch(1), 11, False)) / 2
    both = [torch.zeros_like(g) for _ in range(2)]
    dist.all_gather(both, g)
    torch.save({"ddp": g, "mean": mean, "other": both[1 - rank]}, f"{out}/rank{rank}.pt")
    dist.destroy_process_group()


def test_ddp_over_gloo_averages_gradients_and_the_ranks_agree(tmp_path: Path) -> None:
    mp.spawn(_ddp_rank, args=(_free_port(), str(tmp_path)), nprocs=2, join=True)
    for rank in (0, 1):
        r = torch.load(tmp_path / f"rank{rank}.pt")
        assert torch.allclose(r["ddp"], r["mean"], atol=1e-6, rtol=1e-4)
        assert torch.equal(r["ddp"], r["other"])
