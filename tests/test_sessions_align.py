"""Aligned reader: values on the grid against the known trajectory, nearest images, gaps, pauses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_sessions_helpers import PERIOD, T0, K, make_sample, pose_at, q_at, record_episode

from sessions.align import GRID, AlignConfig, Gap, read_aligned
from sessions.capture import EpisodeCapture
from sessions.episode import Calibration
from sessions.errors import AlignmentError, EpisodeFileError
from sessions.recorder import RecorderConfig
from sessions.store import EpisodeRecord, EpisodeStore

#: (grid step, lateness [s]) of each sample a loaded live loop hands over: steps 5 and 11 come
#: late within their step, steps 6, 15 and 16 get none (sessions.live counts them as drops).
LATE_AND_MISSED = [(k, 0.09 if k in (5, 11) else 0.0) for k in range(20) if k not in (6, 15, 16)]


def record_late_and_missed(store: EpisodeStore) -> EpisodeRecord:
    """An episode recorded as ``LATE_AND_MISSED`` says: 17 samples, 3 missed grid steps."""
    cap = EpisodeCapture.open(store, task="pickplace", modality="robot",
                              calibration=Calibration(T_world_cam=np.eye(4), intrinsics=K),
                              t0_ns=T0, config=RecorderConfig(block_when_full=True, fsync=False))
    for k, late_s in LATE_AND_MISSED:
        assert cap.submit(make_sample(T0 + k * PERIOD + int(late_s * 1e9)))
    cap.recorder.count_drops(3)  # as LiveSession.stop_recording does with its missed steps
    return cap.stop(T0 + 20 * PERIOD)


def test_streams_are_interpolated_onto_the_grid(tmp_path):
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=20)  # every stream lags the grid by PERIOD / 3
    ep = read_aligned(tmp_path / rec.file)
    assert ep.n_steps == 20 and ep.segments == [(0, 20)] and not ep.gaps
    t_s = ep.t_ns / 1e9
    inner = slice(1, 19)  # the last step has no later stream sample: held, not extrapolated
    for k in range(20)[inner]:
        want = pose_at(t_s[k])
        got = ep.T_base_tcp[k]
        np.testing.assert_allclose(got[:3, 3], want[:3, 3], atol=1e-9)
        angle = (Rotation.from_matrix(got[:3, :3]).inv() * Rotation.from_matrix(want[:3, :3]))
        assert angle.magnitude() < 1e-9
        np.testing.assert_allclose(ep.q[k], q_at(t_s[k]), atol=1e-9)
        np.testing.assert_allclose(ep.hand_joints[k], 0.1 * t_s[k], atol=1e-9)
    # images: nearest in time, i.e. the frame captured PERIOD/3 before the step
    for k in range(20):
        lagged = (ep.t_ns[k] - PERIOD // 3) // PERIOD % 250
        assert ep.ext_color[k, 0, 0, 0] == lagged
        assert ep.depth[k, 0, 0] == 1000 + (ep.t_ns[k] - PERIOD // 3) // PERIOD % 1000
    assert ep.ego_color.shape == (20, 48, 64, 3)
    assert ep.intrinsics == K and ep.task == "pickplace" and ep.modality == "robot"
    np.testing.assert_allclose(ep.T_world_tcp, ep.T_world_base @ ep.T_base_tcp)


def test_thumbnails_every_few_steps(tmp_path):
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=20)
    full = read_aligned(tmp_path / rec.file)
    ep = read_aligned(tmp_path / rec.file, AlignConfig(image_stride=5, max_size=16))
    assert ep.image_steps.tolist() == [0, 5, 10, 15] and ep.n_steps == 20
    assert ep.ext_color.shape == (4, 12, 16, 3) and ep.ego_color.shape == (4, 12, 16, 3)
    assert ep.depth.shape == (4, 12, 16)
    np.testing.assert_array_equal(ep.depth, full.depth[::5, ::4, ::4])  # measured values only
    np.testing.assert_allclose(ep.ext_color[:, 0, 0].astype(int), full.ext_color[::5, 0, 0],
                               atol=3)  # fmt: skip
    np.testing.assert_array_equal(full.image_steps, np.arange(20))
    with pytest.raises(ValueError, match="image_stride"):
        AlignConfig(image_stride=0)
    with pytest.raises(ValueError, match="max_size"):
        AlignConfig(max_size=2)


def test_pause_splits_segments_and_is_reported(tmp_path):
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=30, pause=(10, 20))
    ep = read_aligned(tmp_path / rec.file, AlignConfig(images=False))
    assert ep.n_steps == 20 and ep.segments == [(0, 10), (10, 20)]
    (start, end, reason), = ep.pauses
    assert (start, end) == pytest.approx((1.0, 2.0)) and reason == "infeasible:speed_limit"
    assert ep.ext_color is None and ep.depth is None


def test_missed_grid_steps_are_gaps_that_split_segments(tmp_path):
    """A grid step without a sample splits the segment even when the samples around it are
    only 1.1 periods apart; a sample late within its own step (1.9 periods after the one
    before) is no gap (issue 14)."""
    with EpisodeStore(tmp_path) as store:
        rec = record_late_and_missed(store)
    ep = read_aligned(tmp_path / rec.file, AlignConfig(images=False))
    assert ep.n_steps == 17 and ep.segments == [(0, 6), (6, 14), (14, 17)]
    grid = [g for g in ep.gaps if g.stream == GRID]
    assert grid == [Gap(GRID, 6, 6, pytest.approx(0.11), 1),
                    Gap(GRID, 14, 14, pytest.approx(0.3), 2)]  # fmt: skip
    assert grid == ep.gaps  # every stream has data at each sample's time


def test_a_stream_that_stops_is_reported_as_a_gap(tmp_path):
    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(store, task="stack", modality="robot",
                                  calibration=Calibration(intrinsics=K), t0_ns=T0,
                                  config=RecorderConfig(block_when_full=True, fsync=False))
        frozen = make_sample(T0 + 7 * PERIOD)  # the last frame the camera delivers
        for i in range(20):
            s = make_sample(T0 + i * PERIOD)
            if i >= 8:  # the camera stalls: the session keeps handing over its last frame
                s = type(s)(s.t_ns, s.state, s.poses, frozen.ext, s.ego, None, s.hand, s.joints,
                            s.gripper)  # fmt: skip
            cap.submit(s)
        rec = cap.stop(T0 + 20 * PERIOD)
    ep = read_aligned(tmp_path / rec.file, AlignConfig(image_tolerance_s=0.15))
    gaps = {g.stream: g for g in ep.gaps}
    assert set(gaps) == {"ext_color", "depth"}
    assert (gaps["ext_color"].start, gaps["ext_color"].stop) == (9, 20)  # 0.2 s > 0.15 s
    assert gaps["ext_color"].worst_s == pytest.approx(1.2)
    assert ep.ext_color[19, 0, 0, 0] == 17  # frame of step 7 (10 + 7): filled, never invented


def test_bad_files_give_clear_errors(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"nope")
    with pytest.raises(EpisodeFileError, match=r"x\.mcap: not an MCAP file"):
        read_aligned(bad)
    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(store, task="stack", modality="hand", calibration=Calibration(),
                                  t0_ns=T0)
        rec = cap.stop(T0)
    with pytest.raises(AlignmentError, match="has no samples"):
        read_aligned(tmp_path / rec.file)
