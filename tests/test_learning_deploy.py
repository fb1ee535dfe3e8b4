"""Deployment: ensembler vs direct computation, resampling, the safety gate, the control loop."""

from __future__ import annotations

import numpy as np
import pytest

from core.robot import Q_HOME, QD_MAX
from core.safety import SafetyConfig, SafetyGate, SafetyReason
from hal.mock.camera import MockCamera
from hal.mock.headset import MockHeadset
from hal.mock.robot import MockRobot
from hal.mock.world import MockWorld
from hal.mock.world_config import WorldConfig
from learning import features
from learning.deploy.ensemble import TemporalEnsembler
from learning.deploy.loop import ControlLoop, DeployConfig
from learning.deploy.policy import Observation, ObservationError
from learning.deploy.resample import LowPass, resample_chunk
from learning.deploy.sources import DeployCalibration, HalSource


def direct_ensemble(chunks: list[tuple[int, np.ndarray]], t: int, m: float) -> np.ndarray | None:
    props = [a[t - t0] for t0, a in chunks if t0 <= t < t0 + len(a)]
    if not props:
        return None
    w = np.array([np.exp(-m * i) for i in range(len(props))])
    return sum(wi * p for wi, p in zip(w, props, strict=True)) / w.sum()


def test_ensembler_matches_direct_computation_including_zero_actions() -> None:
    rng = np.random.default_rng(0)
    chunks = [(t0, rng.normal(size=(10, 3))) for t0 in range(0, 30, 4)]
    chunks[2][1][:, :] = 0.0  # an all-zero chunk is a real prediction, not "missing"
    ens = TemporalEnsembler(m=0.1)
    for t0, a in chunks:
        ens.add(t0, a)
    for t in range(30, 40):
        assert ens.act(t) is None or np.allclose(ens.act(t), direct_ensemble(chunks, t, 0.1))
    ens = TemporalEnsembler(m=0.1)
    added = []
    for t in range(40):
        for t0, a in chunks:
            if t0 == t:
                ens.add(t0, a)
                added.append((t0, a))
        got, want = ens.act(t), direct_ensemble(added, t, 0.1)
        assert (got is None) == (want is None)
        if got is not None:
            assert np.allclose(got, want)
    with pytest.raises(ValueError, match="NaN"):
        ens.add(50, np.full((3, 3), np.nan))


def test_resampling_between_dataset_and_control_rate() -> None:
    chunk = np.array([[1.0], [2.0], [3.0], [4.0]])  # 10 Hz targets at 0.1 .. 0.4 s
    out = resample_chunk(np.array([0.0]), chunk, 0.1, 0.04)
    assert out.shape == (11, 1)
    assert np.allclose(out[:, 0], np.arange(11) * 0.4)  # linear ramp 10 units/s
    lp = LowPass(tau=0.04, dt=0.04)
    lp.reset(np.zeros(1))
    assert lp(np.ones(1))[0] == pytest.approx(0.5)


def test_safety_gate_refuses_each_violation() -> None:
    class Always:
        def in_collision(self, q: object) -> bool:
            return True

        def query(self, q: object, margin: float | None = 0.0, *,
                  opening_m: float | None = None) -> tuple[dict[str, float], bool]:  # fmt: skip
            return {"forearm": 0.03, "finger_left": -0.004}, True

    dt = 0.04
    gate = SafetyGate(SafetyConfig(dt=dt))
    q = Q_HOME.copy()
    assert gate.check(q + 0.01, q).ok
    gate.reset()
    cases = {
        SafetyReason.NON_FINITE: q + np.array([np.nan, 0, 0, 0, 0, 0]),
        SafetyReason.JOINT_LIMIT: np.array([0.0, -1.5, 3.2, -1.5, -1.5, 0.0]),
        SafetyReason.SPEED_LIMIT: q + np.array([QD_MAX[0] * dt, 0, 0, 0, 0, 0]),
    }
    for reason, cmd in cases.items():
        d = gate.check(cmd, q)
        assert not d.ok and d.reason is reason, (reason, d)
    far = SafetyGate(SafetyConfig(dt=dt, lag_ticks=0.5))
    assert far.check(q + 0.04, q).reason is SafetyReason.STEP_LIMIT  # base bound 0.031 rad
    assert SafetyGate(self_collision=Always()).check(q, q).reason is SafetyReason.SELF_COLLISION
    env = SafetyGate(environment=Always())
    d = env.check(q, q)
    assert d.reason is SafetyReason.ENVIRONMENT_COLLISION
    assert d.detail.startswith("finger_left 4.0 mm into the depth cloud"), d.detail
    assert len(gate.refusals) == 3 and all(r.detail for r in gate.refusals)


@pytest.fixture
def rig():
    world = MockWorld(WorldConfig(task="pickplace", seed=3, mode="robot", width=160, height=120))
    devs = MockRobot(world=world), MockCamera(world=world), MockHeadset(world=world)
    for d in devs:
        d.connect()
    yield world, *devs
    for d in devs:
        d.disconnect()


def hold_here(obs: Observation) -> np.ndarray:
    """A 'policy' that plans a gentle 0.1 rad move of the base joint over its chunk."""
    v = features.step_vector(obs.robot.q, obs.robot.T_base_tcp, 1.0)
    chunk = np.repeat(v[None], 10, 0)
    chunk[:, 0] += np.linspace(0.01, 0.1, 10)
    return chunk


def make(world, robot, camera, headset, predict=hold_here, **cfg):
    gate = SafetyGate(SafetyConfig(dt=0.04))
    src = HalSource(
        robot, camera, headset, DeployCalibration(world.T_world_base, world.T_world_cam)
    )
    loop = ControlLoop(
        predict, src, robot, gate, 10.0, lambda: world.t_ns, DeployConfig(synchronous=True, **cfg)
    )
    return loop, gate


def test_loop_moves_the_robot_and_stops_within_one_tick_on_request(rig) -> None:
    world, robot, _camera, _headset = rig
    loop, gate = make(*rig)
    q0 = robot.read_state().q
    for _ in range(10):
        r = loop.tick()
        assert r.stop is None
        world.step(0.04)
    assert robot.read_state().q[0] > q0[0] + 0.02
    loop.request_stop()
    r = loop.tick()
    assert r.stop is not None and r.stop.reason is SafetyReason.STOP_REQUEST
    assert gate.refusals[-1].reason is SafetyReason.STOP_REQUEST
    world.step(0.2)
    assert np.allclose(robot.read_state().qd, 0.0, atol=1e-6)


def test_stale_observation_stops_the_robot(rig) -> None:
    world, _robot, _camera, _headset = rig
    loop, _gate = make(*rig)
    loop.tick()
    t = {"now": world.t_ns + int(0.3e9)}
    loop.clock = lambda: t["now"]
    r = loop.tick()
    assert r.stop is not None and r.stop.reason is SafetyReason.STALE and "ms old" in r.stop.detail


def test_nan_in_observation_or_actions_stops_instead_of_acting(rig) -> None:
    _world, _robot, _camera, _headset = rig

    def nan_policy(obs: Observation) -> np.ndarray:
        raise ObservationError("robot state contains NaN or inf")

    loop, _ = make(*rig, predict=nan_policy)
    r = loop.tick()
    assert r.stop is not None and r.stop.reason is SafetyReason.NON_FINITE and r.q is None

    def nan_chunk(obs: Observation) -> np.ndarray:
        c = hold_here(obs)
        c[3, 2] = np.nan
        return c

    loop, _gate = make(*rig, predict=nan_chunk)
    assert loop.tick().stop.reason is SafetyReason.NON_FINITE


def test_camera_frame_state_and_pose_targets_use_the_live_calibration(rig) -> None:
    from learning.deploy.policy import T_base_frame, state_vector
    from learning.deploy.targets import pose_targets

    world, robot, camera, headset = rig
    src = HalSource(
        robot, camera, headset, DeployCalibration(world.T_world_base, world.T_world_cam)
    )
    obs = src.read()
    frame = T_base_frame(obs, "camera")
    v = state_vector(obs.robot, frame)
    want = np.linalg.inv(world.T_world_cam) @ world.T_world_base @ obs.robot.T_base_tcp
    assert np.allclose(features.pose_from_vector(v), want, atol=1e-9)
    assert np.allclose(v[features.Q], obs.robot.q)
    # a chunk that stays where the TCP is: IK back through the calibration gives the same q
    chunk = np.repeat(v[None], 4, 0)
    q = pose_targets(chunk, obs, "camera")
    assert np.allclose(q[:, :6], obs.robot.q, atol=1e-6) and np.allclose(q[:, 6], v[-1])
    # read as base-frame poses the same numbers are somewhere else entirely: for this scene
    # (seed 3) 0.8 m from the base, out of the arm's reach
    assert np.linalg.norm(v[features.POS]) > 0.6
    with pytest.raises(ValueError, match=r"TCP pose 1 of 4 in its chunk has no IK solution"):
        pose_targets(chunk, obs, "base")
    # a pose the arm cannot reach stops the chunk with where it was, not a NaN further on
    far = chunk.copy()
    far[2, features.POS] += (0.0, 0.0, 2.0)  # 2 m further along the camera's optical axis
    with pytest.raises(ValueError, match=r"TCP pose 3 of 4 in its chunk has no IK solution"):
        pose_targets(far, obs, "camera")


def test_arm_holds_while_the_gripper_closes_then_goes_on(rig) -> None:
    world, robot, *_ = rig

    def close_midway(obs: Observation) -> np.ndarray:
        c = hold_here(obs)
        c[3:, features.GRIPPER] = 0.0  # close 0.4 s into the chunk, while the base joint turns
        return c

    loop, _ = make(*rig, predict=close_midway)
    results, readings = [], []
    for _ in range(60):
        r = loop.tick()
        assert r.stop is None
        results.append(r)
        readings.append(robot.read_state().gripper)
        world.step(0.04)
    sent = [(r.tick, r.q, r.gripper) for r in results if r.q is not None]
    first_close = next(i for i, (_, _, g) in enumerate(sent) if g == 0.0)
    k_close, q_close = sent[first_close][0], sent[first_close][1]
    held = [i for i in range(first_close, len(sent)) if np.allclose(sent[i][1], q_close)]
    # held at one q, at one tick index, for as long as the fingers took (the mock: 0.5 s) ...
    assert len(held) >= 5 and {sent[i][0] for i in held} == {k_close}
    # ... then that tick's action is taken (the motion goes on) and the clock runs again
    resumed, nxt = sent[held[-1] + 1], sent[held[-1] + 2]
    assert resumed[0] == k_close and not np.allclose(resumed[1], q_close)
    assert nxt[0] == k_close + 1
    assert min(readings) < 0.05  # it closed all the way (nothing in the fingers here)
    no_wait, _ = make(*rig, predict=close_midway, gripper_wait_s=0.0)
    ticks = []
    for _ in range(20):
        ticks.append(no_wait.tick().tick)
        world.step(0.04)
    assert ticks == list(range(ticks[0], ticks[0] + 20))  # never held


# ---- running the loop: wall clock, simulated clock, the CLI ----------------------------------


class FakeClock:
    """A wall clock [s] that only moves when told (``sleep`` advances it)."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s


def test_a_real_robot_loop_that_overruns_its_tick_says_so_and_stops(rig) -> None:
    from learning.deploy.realtime import EndReason, run_realtime

    world, robot, *_ = rig
    loop, gate = make(*rig)
    clock = FakeClock()

    def on_tick(r) -> None:  # type: ignore[no-untyped-def]
        world.step(0.04)
        if r.tick == 4:
            clock.t += 0.13  # the machine stalls for 130 ms during tick 4

    summary = run_realtime(loop, 10.0, on_tick, clock, clock.sleep)
    assert summary.reason is EndReason.OVERRUN and not summary.clean
    assert "control loop overran its 40 ms tick: 1" in summary.end and summary.ticks == 6
    assert gate.refusals[-1].detail.startswith("control loop overran its 40 ms tick")
    world.step(0.2)
    assert np.allclose(robot.read_state().qd, 0.0, atol=1e-6)  # stopped


def test_late_ticks_within_the_limit_are_counted_not_stopped(rig) -> None:
    from learning.deploy.realtime import EndReason, run_realtime

    world, *_ = rig
    loop, _ = make(*rig)
    clock = FakeClock()

    def on_tick(r) -> None:  # type: ignore[no-untyped-def]
        world.step(0.04)
        clock.t += 0.05 if r.tick % 3 == 0 else 0.0  # 50 ms ticks now and then: late, not lost

    summary = run_realtime(loop, 1.0, on_tick, clock, clock.sleep)
    assert summary.reason is EndReason.DURATION and summary.late_ticks > 0


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):  # type: ignore[no-untyped-def]
    from tests.deploy_fixtures import tiny_checkpoint

    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt"))


@pytest.fixture
def small_hal(tmp_path):  # type: ignore[no-untyped-def]
    from tests.deploy_fixtures import SMALL_WORLD_HAL

    hal = tmp_path / "hal.toml"
    hal.write_text(SMALL_WORLD_HAL)
    return hal


def test_cli_mock_dry_run_passes_on_a_starved_host(checkpoint, small_hal, monkeypatch, capsys):  # type: ignore[no-untyped-def]
    """`armimic deploy --robot mock` on a machine far too slow for 25 Hz: the dry run runs on
    the mock world's clock, sends its commands and ends by its duration, exit 0 (on the wall
    clock it stopped 'stale' on its first tick, or found no egocentric image)."""
    import json

    from console.cli import main
    from tests.deploy_fixtures import slow_host

    slow_host(monkeypatch)
    argv = ["deploy", "--checkpoint", str(checkpoint), "--robot", "mock", "--hal", str(small_hal),
            "--duration", "0.4", "--json"]  # fmt: skip
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["reason"] == "duration" and out["simulated"] and out["refusals"] == []
    assert out["ticks"] == 10 and out["commands"] >= 8


def test_ctrl_c_is_a_normal_end_exit_0_and_no_refusal(checkpoint, small_hal, monkeypatch, capsys):  # type: ignore[no-untyped-def]
    import json
    import signal

    from console.cli import main
    from learning.deploy.policy import PolicyRunner
    from tests.deploy_fixtures import gentle_chunk

    calls = []

    def interrupted(self: PolicyRunner, obs: Observation) -> np.ndarray:
        calls.append(obs.t_ns)
        if len(calls) == 2:  # the operator presses Ctrl-C while the second chunk is planned
            signal.raise_signal(signal.SIGINT)
        return gentle_chunk(obs)

    monkeypatch.setattr(PolicyRunner, "predict", interrupted)
    # joint actions: gentle_chunk moves the base joint (the default, poses, would read its TCP
    # entries in the checkpoint's camera frame)
    argv = ["deploy", "--checkpoint", str(checkpoint), "--robot", "mock", "--hal", str(small_hal),
            "--duration", "5", "--actions", "joint", "--json"]  # fmt: skip
    # the CLI runs under Python's own SIGINT handler (KeyboardInterrupt in the main thread); an
    # earlier test in the same process may have left another one installed
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert main(argv) == 0
    finally:
        signal.signal(signal.SIGINT, previous)
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["reason"] == "stop_request" and out["refusals"] == []
    assert out["end"] == "stop_request: stop requested" and 25 < out["ticks"] < 125


def test_cli_table_plane_is_a_hard_limit_of_the_gate(checkpoint, small_hal, capsys):  # type: ignore[no-untyped-def]
    """--table-z reaches the gate: a table plane above the arm refuses the first command with
    the table reason, and the run ends as a safety stop (exit 1)."""
    import json

    from console.cli import main

    # joint actions: an untrained policy's poses may have no IK solution (a non-finite chunk,
    # refused before the table is checked); its joints reach the gate as they are
    argv = ["deploy", "--checkpoint", str(checkpoint), "--robot", "mock", "--hal", str(small_hal),
            "--duration", "0.4", "--table-z", "0.9", "--actions", "joint", "--json"]  # fmt: skip
    assert main(argv) == 1
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["reason"] == "safety" and out["commands"] == 0
    assert out["refusals"][0]["refusal"] == "table", out["refusals"]
    assert "below the table top (z = 0.900 m" in out["refusals"][0]["detail"]


@pytest.mark.parametrize(
    ("flag", "value", "named"),
    [("--workspace", "1,2,3", "--workspace"), ("--workspace", "0,0,0,1,1,-1", "--workspace"),
     ("--table-z", "low", "--table-z"), ("--duration", "x", "--duration")],
)  # fmt: skip
def test_cli_bad_safety_options_are_json_errors_under_json(flag, value, named, capsys):  # type: ignore[no-untyped-def]
    import json

    from console.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["deploy", "--checkpoint", "x", flag, value, "--json"])
    assert exit_.value.code == 2
    out = json.loads(capsys.readouterr().out.strip())
    assert named in out["error"] and out["command"] == "armimic deploy"
