"""End to end with the truth hidden from the session (issue 15): a mock world with
``reveal_calibration = false`` → calibrate the camera (touch routine, the scripted operator
touching the board's rings) and the robot (TCP touch, the scripted freedrive) → record pick-place
episodes with the depth collision check on → ``armimic process`` accepts them → replay succeeds.

The issue's full version (20 episodes, >= 90 % replay) is ``run_e2e(..., episodes=20)``:
``python -c "from tests.test_calibration_e2e import main; main()"`` (see docs/recording.md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from console.cli import main as cli
from sessions.align import AlignConfig, read_aligned
from sessions.calibrations import current
from sessions.collect import record_episodes
from sessions.episode import EpisodeMeta

#: The truth hidden; the mock then keeps one set-up (base, camera, board) for every episode, as
#: a lab does between takes (``[hal.world] setup_seed``), with the default base jitter.
HIDDEN_HAL = "[hal.world]\nreveal_calibration = false\n"


def _cli_json(argv: list[str]) -> tuple[int, dict[str, object]]:
    """Run ``armimic ARGV --json``; its exit code and its last JSON line."""
    from io import StringIO

    out, saved = StringIO(), sys.stdout
    sys.stdout = out
    try:
        rc = cli([*argv, "--json"])
    finally:
        sys.stdout = saved
    return rc, json.loads(out.getvalue().strip().splitlines()[-1])


def calibrate(hal: str, root: Path) -> dict[str, object]:
    """``armimic calibrate camera --method touch`` and ``calibrate robot --method touch`` on the
    hidden world, as a lab runs them; their residuals and (mock only) errors against the truth."""
    report: dict[str, object] = {}
    for what in ("camera", "robot"):
        rc, r = _cli_json(["calibrate", what, "--method", "touch", "--hal", hal,
                           "--data-dir", str(root)])  # fmt: skip
        assert rc == 0, r
        report.update({f"{what}_residual_mm": r["residual_mm"], f"{what}_error_mm": r["error_mm"],
                       f"{what}_error_deg": r["error_deg"],
                       f"{what}_error_board_mm": r["error_board_mm"]})  # fmt: skip
    return report


def run_e2e(workdir: Path, episodes: int, seed: int = 0) -> dict[str, object]:
    """Calibrate, record ``episodes`` with the collision check on, process, replay."""
    hal = workdir / "hidden.toml"
    hal.write_text(HIDDEN_HAL)
    data = workdir / "data"
    report = calibrate(str(hal), data)
    results = record_episodes("pickplace", episodes, hal_config=str(hal), seed=seed,
                              data_dir=str(data))  # fmt: skip
    report["recorded"] = len(results)
    report["demo_success"] = sum(bool(r.human_success) for r in results)
    report["environment_off"] = [r.record.id for r in results
                                 if _meta(data, r.record.file).no_environment]  # fmt: skip
    report["camera_calibration"] = sorted({_meta(data, r.record.file).camera_calibration["source"]
                                           for r in results})  # fmt: skip
    process = cli(["process", "--data-dir", str(data), "--out", "e2e", "--json"])
    replay = _replay(data)
    report.update(process_rc=process, replay=replay)
    return report


def _meta(data: Path, file: str) -> EpisodeMeta:
    return read_aligned(data / file, AlignConfig(images=False)).meta


def _replay(data: Path) -> dict[str, object]:
    rc, final = _cli_json(["replay", "--all", "--data-dir", str(data)])
    results = final["results"]
    assert isinstance(results, list)
    return {"rc": rc, "rate": final["rate"], "n": len(results)}


def test_calibrate_record_process_replay_with_the_truth_hidden(tmp_path: Path) -> None:
    r = run_e2e(tmp_path, episodes=2)
    # the touch fit's error where it is used (at the board, the workspace), with hand noise
    assert r["camera_error_board_mm"] < 10.0 and r["camera_error_deg"] < 1.0  # type: ignore[operator]
    assert r["robot_error_mm"] < 5.0  # type: ignore[operator]
    assert current(tmp_path / "data", "track_cam") is not None
    assert r["recorded"] == 2 and r["environment_off"] == []   # collision checks on
    assert r["camera_calibration"] == ["stored"]
    assert r["process_rc"] == 0
    replay = r["replay"]
    assert isinstance(replay, dict) and replay["rc"] == 0 and replay["n"] == 2
    assert replay["rate"] >= 0.5


def main() -> None:
    """The issue's full acceptance run: 20 episodes, printed as one JSON line."""
    import tempfile

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    with tempfile.TemporaryDirectory() as d:
        print(json.dumps(run_e2e(Path(d), episodes=n)), flush=True)
