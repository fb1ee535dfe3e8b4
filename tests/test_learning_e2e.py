"""End to end on a tiny dataset: train a few steps, save, resume, deploy on the mock robot."""

from __future__ import annotations

import json

import pytest
import torch
from safetensors import safe_open

from console.cli import main
from learning.act import ACT, ConfigMismatchError, preset
from learning.checkpoint import load_policy, load_weights
from learning.dataset import write_dataset
from learning.eval import run_rollout
from learning.synthetic import synthetic_episode

torch.set_num_threads(1)


@pytest.fixture
def dataset(tmp_path):
    eps = [
        synthetic_episode(f"e{i}", steps=25, hw=(96, 128), seed=i, hand_only=i == 2)
        for i in range(3)
    ]
    write_dataset(tmp_path / "ds", eps, 10.0)
    return tmp_path / "ds"


def test_train_save_resume_deploy(dataset, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setenv("ARMIMIC_DATA_DIR", str(tmp_path / "data"))
    run = tmp_path / "run"
    args = [
        "train",
        "--dataset",
        str(dataset),
        "--out",
        str(run),
        "--preset",
        "cpu",
        "--batch",
        "2",
        "--log-every",
        "1",
        "--save-every",
        "2",
        "--threads",
        "1",
        "--view-rotation",  # synthetic images are no camera's: no intrinsics to turn them by
        "0",
    ]
    assert main([*args, "--steps", "3", "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    progress = [x for x in lines if "step" in x]
    assert [p["step"] for p in progress] == [1, 2, 3]
    assert {"loss", "it_s", "eta_s", "total_steps", "lr"} <= set(progress[0])
    assert progress[0]["lr"] > progress[-1]["lr"]  # linear decay
    with safe_open(str(run / "model.safetensors"), "pt") as f:
        meta = f.metadata()
    assert json.loads(meta["config"])["dec_layers"] == preset("cpu").dec_layers
    assert "stats" in meta and meta["step"] == "3"
    assert main([*args, "--steps", "5", "--resume"]) == 0
    out = capsys.readouterr().out
    assert "step 4/5" in out and "step 5/5" in out and "it/s" in out
    assert len((run / "metrics.jsonl").read_text().splitlines()) == 5
    assert main([*args, "--steps", "3"]) == 2  # a run is there already: an error, not a new run
    assert "already holds a run" in capsys.readouterr().err
    bundle = load_policy(run)
    assert bundle.step == 5
    with pytest.raises(ConfigMismatchError, match="another config"):
        load_weights(ACT(bundle.config.replace(hidden_dim=64)), run)
    # closed loop on the mock robot (lockstep): the untrained policy must run or stop safely
    r = run_rollout(bundle, "pickplace", seed=0, max_time_s=1.5)
    assert r.end in ("timeout", "success") or r.end.startswith("stopped: ")
    # the CLI dry run on the mock robot, on the mock world's clock: its whole duration, end to
    # end with the policy (it stopped "stale" or found no egocentric image on the wall clock)
    assert (
        main(["deploy", "--checkpoint", str(run), "--robot", "mock", "--duration", "1.0", "--json"])
        == 0
    )
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["reason"] == "duration" and summary["ticks"] == 25 and summary["simulated"]
    assert summary["commands"] > 0 and summary["refusals"] == []


def test_train_and_evaluate_return_results_not_dicts(dataset, tmp_path) -> None:
    from learning.act import preset
    from learning.eval import EvalResult, Rollout, evaluate
    from learning.train import TrainOptions, TrainResult, train

    seen = []
    config = preset("cpu").replace(batch_size=2, view_rotation_deg=0.0)  # synthetic: no intrinsics
    opts = TrainOptions(dataset, tmp_path / "r", config, steps=2, log_every=1, save_every=2)
    result = train(opts, seen.append)
    assert isinstance(result, TrainResult) and result.steps_done == 2
    assert result.run == tmp_path / "r" and result.final_loss == seen[-1].loss
    assert [p.step for p in seen] == [1, 2] and seen[0].total_steps == 2
    assert json.loads(json.dumps(result.to_dict()))["run"] == str(tmp_path / "r")
    ev = evaluate(tmp_path / "r", "pickplace", rollouts=1, max_time_s=0.4)
    assert isinstance(ev, EvalResult) and ev.rollouts == 1 and ev.step == 2
    assert isinstance(ev.results[0], Rollout) and ev.success_rate in (0.0, 1.0)
    assert json.loads(json.dumps(ev.to_dict()))["results"][0]["seed"] == 0


def test_bad_dataset_and_checkpoint_give_clear_errors(dataset, tmp_path, capsys) -> None:
    (dataset / "episodes" / "e1.npz").unlink()
    rc = main(["train", "--dataset", str(dataset), "--out", str(tmp_path / "r"), "--steps", "1"])
    assert rc == 2 and "e1.npz" in capsys.readouterr().err
    rc = main(["eval", "--checkpoint", str(tmp_path / "nothing"), "--rollouts", "1"])
    assert rc == 2 and "no checkpoint" in capsys.readouterr().err
    fresh = tmp_path / "fresh"  # a data folder eval only reads: a typo creates nothing
    rc = main(["eval", "--checkpoint", "run1", "--data-dir", str(fresh), "--rollouts", "1"])
    assert rc == 2 and "no checkpoint" in capsys.readouterr().err and not fresh.exists()


def test_a_checkpoint_knows_its_task_and_eval_defaults_to_it(tmp_path, capsys) -> None:
    import dataclasses

    from safetensors.torch import load_file, save_file

    from learning.checkpoint import MODEL_FILE, read_tasks
    from learning.eval import policy_task
    from learning.train import TrainOptions, train

    config = preset("cpu").replace(batch_size=2, view_rotation_deg=0.0)  # synthetic: no intrinsics
    runs = {}
    for name, tasks in (("stack", ["stack"] * 3), ("two", ["stack", "pickplace", "stack"]),
                        ("synth", [None] * 3)):  # fmt: skip
        eps = [synthetic_episode(f"e{i}", steps=25, hw=(96, 128), seed=i) for i in range(3)]
        eps = [e if t is None else dataclasses.replace(e, task=t)
               for e, t in zip(eps, tasks, strict=True)]  # fmt: skip
        write_dataset(tmp_path / f"ds_{name}", eps, 10.0)
        runs[name] = tmp_path / f"r_{name}"
        train(TrainOptions(tmp_path / f"ds_{name}", runs[name], config, steps=1, save_every=1))
    assert read_tasks(runs["stack"]) == ("stack",) and policy_task(runs["stack"]) == "stack"
    assert read_tasks(runs["two"]) == ("pickplace", "stack")
    for name in ("two", "synth"):  # several tasks, or one the mock world does not have
        with pytest.raises(ValueError, match="--task"):
            policy_task(runs[name])
        assert policy_task(runs[name], "pickplace") == "pickplace"
    # the CLI evaluates on the trained task by default, and warns when told another one
    capsys.readouterr()
    argv = ["eval", "--checkpoint", str(runs["stack"]), "--rollouts", "1", "--max-time", "0.3",
            "--json"]  # fmt: skip
    assert main(argv) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["task"] == "stack" and "warning" not in out.err
    assert main([*argv, "--task", "pickplace"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["task"] == "pickplace"
    assert "was trained on stack episodes; evaluating it on pickplace" in out.err
    rc = main(["eval", "--checkpoint", str(runs["synth"]), "--rollouts", "1", "--json"])
    assert rc == 2 and "--task" in json.loads(capsys.readouterr().out)["error"]
    # a checkpoint from before tasks were recorded: pickplace, as eval always assumed
    model = runs["stack"] / MODEL_FILE
    with safe_open(str(model), framework="pt") as f:
        meta = {k: v for k, v in (f.metadata() or {}).items() if k != "tasks"}
    save_file(load_file(str(model)), str(model), meta)
    assert read_tasks(runs["stack"]) == () and policy_task(runs["stack"]) == "pickplace"
