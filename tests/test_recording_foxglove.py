"""Recordings as Foxglove reads them: Unix-epoch times, foxglove schemas for the robot, hand, cloud
and events, lossless depth, flat metadata; files of the older layout still read the same."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set
from scipy.spatial.transform import Rotation
from test_sessions_helpers import PERIOD, T0, K, make_sample, record_episode

from core.environment import capsules_in_base
from core.robot import GRIPPER, LINK_CAPSULES
from sessions import scene, schema
from sessions.align import read_aligned
from sessions.capture import EpisodeCapture
from sessions.episode import Calibration
from sessions.mcapfile import read_header
from sessions.recorder import RecorderConfig
from sessions.store import EpisodeStore

DAY_NS = 86_400 * 10**9


def messages(path: Path) -> list[tuple[str, str, int, int, Any]]:
    """(topic, schema name, log_time, publish_time, decoded) of every message, by the stock
    mcap reader with the protobuf decoder."""
    out: list[tuple[str, str, int, int, Any]] = []
    factory = DecoderFactory()
    with open(path, "rb") as f:
        for sch, ch, msg in make_reader(f).iter_messages():
            assert sch is not None
            decode = factory.decoder_for(ch.message_encoding, sch) or json.loads
            out.append((ch.topic, sch.name, msg.log_time, msg.publish_time, decode(msg.data)))
    return out


def test_new_file_has_epoch_times_and_foxglove_schemas(tmp_path):
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=12, pause=(4, 6))
        path = store.file_path(rec)
    msgs = messages(path)
    now = time.time_ns()
    assert all(abs(lt - now) < DAY_NS and abs(pt - now) < DAY_NS for _, _, lt, pt, _ in msgs)
    stamped = [m for _, name, _, _, m in msgs if name.startswith("foxglove.")
               and name != "foxglove.SceneUpdate"]  # fmt: skip
    assert all(abs(schema.unstamp(m.timestamp) - now) < DAY_NS for m in stamped)
    names = {topic: name for topic, name, *_ in msgs}
    assert names[schema.ROBOT_SCENE] == names[schema.HAND_SCENE] == "foxglove.SceneUpdate"
    assert names[schema.EXT_CLOUD] == "foxglove.PointCloud"
    assert names[schema.LOG] == "foxglove.Log"
    assert names[schema.ROBOT_JOINTS] == "foxglove.JointStates"
    assert names[schema.EXT_DEPTH] == "foxglove.CompressedImage"
    logs = [m for topic, _, _, _, m in msgs if topic == schema.LOG]
    assert [(m.name, m.message) for m in logs] == [
        ("pause", "recording pause start: infeasible:speed_limit"),
        ("pause", "recording pause end: infeasible:speed_limit")]
    # the monotonic stamps stay in the JSON payloads: the grid reads back on the session clock
    ep = read_aligned(path)
    assert ep.t_ns.tolist() == [T0 + i * PERIOD for i in range(12) if not 4 <= i < 6]


def test_metadata_has_flat_keys_next_to_the_json(tmp_path):
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=3)
        path = store.file_path(rec)
    with open(path, "rb") as f:
        records = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    episode = records[schema.META_EPISODE]
    assert json.loads(episode["json"])["id"] == rec.id == episode["id"]
    assert episode["task"] == "pickplace" and episode["log_time_clock"] == "unix"
    assert int(episode["log_time_offset_ns"]) == read_header(path).meta.wall_offset_ns
    assert episode["start_time"] == time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(
        read_header(path).meta.start_wall_ns / 1e9))  # fmt: skip
    assert records[schema.META_CALIBRATION]["intrinsics.fx"] == str(K.fx)
    assert records[schema.META_SUMMARY]["frames"] == "3"


def test_robot_scene_is_the_capsules_at_the_recorded_q(tmp_path):
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=3)
        path = store.file_path(rec)
    msgs = messages(path)
    q = next(m for t, _, _, _, m in msgs if t == schema.JOINT_STATE)["position"]
    joints = next(m for t, _, _, _, m in msgs if t == schema.ROBOT_JOINTS)
    assert [j.position for j in joints.joints[:6]] == q
    assert joints.joints[6].name == scene.GRIPPER_JOINT
    assert joints.joints[6].position == GRIPPER.stroke / 2  # opening 1.0 in the helper
    (ent,) = next(m for t, _, _, _, m in msgs if t == schema.ROBOT_SCENE).entities
    p0, p1, r = capsules_in_base(q, opening_m=GRIPPER.stroke)
    assert ent.frame_id == "base" and len(ent.cylinders) == len(LINK_CAPSULES)
    for i, cyl in enumerate(ent.cylinders):
        o, c = cyl.pose.orientation, cyl.pose.position
        axis = Rotation.from_quat([o.x, o.y, o.z, o.w]).apply([0.0, 0.0, cyl.size.z])
        np.testing.assert_allclose([c.x - axis[0] / 2, c.y - axis[1] / 2, c.z - axis[2] / 2],
                                   p0[i], atol=1e-9)  # fmt: skip
        np.testing.assert_allclose([c.x + axis[0] / 2, c.y + axis[1] / 2, c.z + axis[2] / 2],
                                   p1[i], atol=1e-9)  # fmt: skip
        assert cyl.size.x == cyl.size.y == 2 * r[i]
    assert len(ent.spheres) == 2 * len(LINK_CAPSULES)


def test_hand_scene_draws_the_tracked_joints_and_their_bones():
    P = np.arange(75, dtype=np.float64).reshape(25, 3) / 100
    P[9] = np.nan  # index fingertip untracked
    (ent,) = scene.hand_scene(0, P).entities
    assert len(ent.spheres) == 24 and ent.frame_id == "world"
    (line,) = ent.lines
    assert len(line.points) == 2 * 23  # 24 bones, less the one to the lost fingertip
    assert (line.points[0].x, line.points[1].x) == (P[0, 0], P[1, 0])  # wrist -> thumb root


def test_depth_round_trips_bit_exactly_and_the_cloud_is_the_depth_deprojected(tmp_path):
    rng = np.random.default_rng(3)
    depth = [rng.integers(0, 65536, (48, 64), dtype=np.uint16) for _ in range(4)]
    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(store, task="pickplace", modality="robot",
                                  calibration=Calibration(intrinsics=K), t0_ns=T0,
                                  config=RecorderConfig(block_when_full=True, fsync=False))
        for i, d in enumerate(depth):
            s = make_sample(T0 + i * PERIOD)
            assert s.ext is not None
            assert cap.submit(dataclasses.replace(s, ext=dataclasses.replace(s.ext, depth=d)))
        rec = cap.stop(T0 + 4 * PERIOD)
        path = store.file_path(rec)
    ep = read_aligned(path)
    assert ep.depth is not None and ep.depth.dtype == np.uint16
    assert all(np.array_equal(a, b) for a, b in zip(ep.depth, depth, strict=True))
    clouds = [m for t, _, _, _, m in messages(path) if t == schema.EXT_CLOUD]
    assert len(clouds) == 1  # one per cloud_period_s (1 s) of a 0.4 s episode
    pts = scene.cloud_points(clouds[0])
    assert clouds[0].frame_id == "cam_ext" and len(pts) > 0
    assert np.all(pts[:, 2] > 0) and np.all(np.linalg.norm(pts, axis=1) <= scene.CLOUD_MAX_RANGE_M)


def write_old_layout(new: Path, old: Path) -> None:
    """Rewrite a new file as the recorder wrote files before: monotonic log/publish times,
    depth as 16UC1 RawImage, metadata as the ``json`` key only."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    header = read_header(new)
    off = header.clock.offset_ns
    with open(new, "rb") as f, open(old, "wb") as out:
        reader = make_reader(f)
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start()
        for m in reader.iter_metadata():
            w.add_metadata(m.name, {"json": m.metadata["json"]})
        raw = w.register_schema("foxglove.RawImage", "protobuf",
                                build_file_descriptor_set(RawImage).SerializeToString())
        channels: dict[str, int] = {}
        for sch, ch, msg in reader.iter_messages():
            assert sch is not None
            data = msg.data
            if ch.topic == schema.EXT_DEPTH:
                dec = CompressedImage.FromString(data)
                d = schema.depth_array(dec)
                ts = schema.stamp(schema.unstamp(dec.timestamp) - off)
                data = RawImage(timestamp=ts, frame_id="cam_ext", width=d.shape[1],
                                height=d.shape[0], encoding="16UC1", step=2 * d.shape[1],
                                data=d.astype("<u2").tobytes()).SerializeToString()
            if ch.topic not in channels:
                sid = raw if ch.topic == schema.EXT_DEPTH else w.register_schema(
                    sch.name, sch.encoding, sch.data)  # fmt: skip
                channels[ch.topic] = w.register_channel(ch.topic, ch.message_encoding, sid)
            w.add_message(channels[ch.topic], msg.log_time - off, data, msg.publish_time - off)
        w.finish()


def test_older_files_with_monotonic_log_time_read_identically(tmp_path):
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=10, pause=(3, 5))
        new = store.file_path(rec)
    old = tmp_path / "old.mcap"
    write_old_layout(new, old)
    with open(old, "rb") as f:
        assert min(m.log_time for _, _, m in make_reader(f).iter_messages()) == T0
    assert not read_header(old).clock.unix and read_header(new).clock.unix
    a, b = read_aligned(new), read_aligned(old)
    assert a.t_ns.tolist() == b.t_ns.tolist() == [T0 + i * PERIOD for i in range(10)
                                                  if not 3 <= i < 5]  # fmt: skip
    for name in ("q", "T_base_tcp", "T_world_head", "hand_joints", "gripper"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.depth is not None and b.depth is not None and np.array_equal(a.depth, b.depth)
    assert a.gaps == b.gaps and a.segments == b.segments and a.pauses == b.pauses


def test_episodes_open_prints_the_file_and_how_to_view_it(tmp_path, capsys):
    from console.cli import main

    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=3)
        path = store.file_path(rec).resolve()
    d = ["--data-dir", str(tmp_path)]
    assert main(["episodes", "open", rec.id[-4:], *d, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["id"] == rec.id and out["path"] == str(path)
    assert out["size_bytes"] == path.stat().st_size
    assert out["view"]["app"] == "https://app.foxglove.dev"
    assert out["view"]["copy"].startswith("scp ") and out["view"]["copy"].endswith(f":{path} .")
    assert out["view"]["layout"].endswith("docs/foxglove-layout.json")
    assert main(["episodes", "open", rec.id, *d]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0] == str(path) and "Open local file" in text[2]
    assert main(["episodes", "open", "no-such-episode", *d]) != 0


def test_the_foxglove_layout_shows_topics_the_recorder_writes(tmp_path):
    layout = json.loads((Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json"
                         ).read_text())  # fmt: skip
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=4, pause=(1, 2))  # a pause: a line on /log
        written = {t for t, *_ in messages(store.file_path(rec))}
    cfg = layout["configById"]
    shown = {t for c in cfg.values() for t in c.get("topics", {}) if c["topics"][t]["visible"]}
    shown |= {c["imageMode"]["imageTopic"] for c in cfg.values() if "imageTopic" in
              c.get("imageMode", {})}  # fmt: skip
    shown |= {p["value"].split(".")[0] for c in cfg.values() for p in c.get("paths", [])}
    shown |= {c["topicToRender"] for c in cfg.values() if "topicToRender" in c}
    assert shown - written == set(), shown - written
    assert {schema.ROBOT_SCENE, schema.HAND_SCENE, schema.EXT_CLOUD, schema.LOG} <= shown


def _leaves(node: object) -> set[str]:
    if isinstance(node, str):
        return {node}
    assert isinstance(node, dict)
    return _leaves(node["first"]) | _leaves(node["second"])


def test_every_layout_panel_is_placed():
    layout = json.loads((Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json"
                         ).read_text())  # fmt: skip
    assert _leaves(layout["layout"]) == set(layout["configById"])


def test_a_recovered_file_keeps_its_unix_clock(tmp_path):
    from sessions.recovery import recover_file

    with EpisodeStore(tmp_path / "store") as store:
        rec = record_episode(store, n=30)
        full = store.file_path(rec)
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])  # a crash: no footer, a partial chunk
    summary = recover_file(cut, tmp_path / "trash")
    header = read_header(cut)
    assert header.clock == read_header(full).clock and header.clock.unix
    ep = read_aligned(cut)
    assert 0 < ep.n_steps == summary.frames < 30
    assert ep.t_ns.tolist() == [T0 + i * PERIOD for i in range(ep.n_steps)]
    assert summary.first_ns == T0  # the summary is on the session clock, as before


def test_event_log_lines():
    from sessions.recorder import event_log_line

    assert event_log_line(schema.FEASIBILITY, {
        "kind": "state", "from_state": "tracking", "to_state": "infeasible",
        "reason": "joint_limit"}) == ("feasibility", "tracking -> infeasible (joint_limit)", True)
    assert event_log_line(schema.FEASIBILITY, {
        "kind": "state", "from_state": "awaiting_realign", "to_state": "tracking",
        "reason": None}) == ("feasibility", "awaiting_realign -> tracking", False)
    assert event_log_line(schema.FEASIBILITY, {"kind": "solution", "solution_index": 2,
                                               "n_solutions": 8}) == (
        "feasibility", "IK solution 2 selected (of 8)", False)
    assert event_log_line(schema.EVENTS, {"kind": "drops", "data": {"total": 3}}) == (
        "session", 'drops: {"total": 3}', True)
    assert event_log_line(schema.SAMPLE, {"step": 0}) is None
