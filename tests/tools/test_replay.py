"""Recorded flights with video, and replay (issue 20): `blimp-gs fly` keeps each camera's received
JPEGs beside the tlog (groundstation/recording.py), bounded on disk, and `blimp-log replay`
re-runs vision, estimation and the swarm layout over the session. The flight test records a real
`blimp-sitl run` (three blimps, real firmware, MJPEG over HTTP) with the real `blimp-gs fly`, in
real time, then replays it: the same detections in every frame, the same track estimates bit
for bit, the layout within the microsecond of its telemetry stamps."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.recording import VideoReader, VideoRecorder
from tests.conftest import free_port_base
from tests.sitl.conftest import needs_firmware
from tools.blimp_log.reader import TlogReader

REPO = Path(__file__).resolve().parents[2]
FLY_S = 8.0


def fake_jpeg(k: int, size: int = 100) -> bytes:
    return b"\xff\xd8" + bytes([k % 251]) * (size - 4) + b"\xff\xd9"


def test_the_recorder_keeps_the_bytes_it_was_given_and_their_times(tmp_path):
    rec = VideoRecorder(tmp_path / "video", t0=100.0)
    for k in range(1, 6):
        for obs in (1, 2):
            assert rec.write(obs, k, 100.0 + 0.1 * k, fake_jpeg(10 * obs + k))
    assert not rec.write(1, 6, 100.7, b"not a jpeg") and rec.refused == 1
    rec.close()
    assert not rec.write(1, 7, 100.8, fake_jpeg(7))            # closed: nothing more
    got = list(VideoReader(tmp_path / "video"))
    assert [(f.observer, f.seq) for f in got] == [(o, k) for k in range(1, 6) for o in (1, 2)]
    assert all(f.jpeg == fake_jpeg(10 * f.observer + f.seq) for f in got)
    # the session time: the camera clock's reading minus the session's start, as the pipeline
    assert [f.captured_s for f in got if f.observer == 1] == [(100.0 + 0.1 * k) - 100.0
                                                            for k in range(1, 6)]
    assert sorted(p.name for p in (tmp_path / "video").iterdir()) == [
        "blimp1-0.mjpg", "blimp2-0.mjpg", "index.jsonl"]


def test_the_video_is_bounded_the_oldest_segments_go_first(tmp_path):
    """1000-byte frames, 3000-byte segments, at most 8000 bytes: after 30 frames of one camera
    the disk holds at most the cap, the newest frames are all there, the oldest are gone (their
    index lines stay and read back without bytes)."""
    rec = VideoRecorder(tmp_path / "v", t0=0.0, max_bytes=8000, segment_bytes=3000)
    for k in range(30):
        rec.write(1, k, float(k), fake_jpeg(k, 1000))
    rec.close()
    on_disk = sum(p.stat().st_size for p in (tmp_path / "v").glob("*.mjpg"))
    assert on_disk == rec.bytes_on_disk <= 8000 and rec.bytes_written == 30_000
    assert rec.deleted_segments == 8
    got = list(VideoReader(tmp_path / "v"))
    assert len(got) == 30
    kept = [f.seq for f in got if f.jpeg is not None]
    assert kept == list(range(24, 30))                         # the newest two segments
    assert all(f.jpeg == fake_jpeg(f.seq, 1000) for f in got if f.jpeg is not None)


def test_a_damaged_index_line_is_skipped_and_a_missing_recording_is_a_clear_error(tmp_path):
    rec = VideoRecorder(tmp_path / "v", t0=0.0)
    rec.write(1, 1, 0.5, fake_jpeg(1))
    rec.write(1, 2, 0.6, fake_jpeg(2))
    rec.close()
    index = tmp_path / "v" / "index.jsonl"
    index.write_text(index.read_text() + '{"observer": 1, "seq": 3, "segm')   # a crash
    reader = VideoReader(tmp_path / "v")
    assert [f.seq for f in reader] == [1, 2] and reader.bad_lines == 1
    with pytest.raises(FileNotFoundError, match="no recorded video .* --no-video"):
        VideoReader(tmp_path / "nothing")
    with pytest.raises(ValueError, match="must be positive"):
        VideoRecorder(tmp_path / "w", t0=0.0, max_bytes=0)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """blimp-sitl run (3 blimps, the vee: each follower sees the leader) and blimp-gs fly --sitl
    3 --arm for FLY_S seconds of real time, recording; returns the session folder."""
    from groundstation.cli import main as gs_main

    logs = tmp_path_factory.mktemp("logs")
    mav, vid = free_port_base(3), free_port_base(3)
    sim = subprocess.Popen(
        [sys.executable, "-m", "sitl", "run", "--blimps", "3", "--scenario", "vee", "--livery",
         "tinted", "--mavlink-port-base", str(mav), "--video-port-base", str(vid)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        banner = [sim.stdout.readline() for _ in range(5)]
        assert any("Ctrl-C" in line for line in banner), banner
        rc = gs_main(["fly", "--sitl", "3", "--duration", str(FLY_S), "--arm", "--log-dir",
                      str(logs), "--mavlink-port-base", str(mav), "--video-port-base", str(vid)])
        assert rc == 0
    finally:
        sim.terminate()
        sim.wait(timeout=20)
    (folder,) = logs.iterdir()
    return folder


@needs_firmware
def test_fly_records_every_cameras_received_jpegs_beside_the_tlog(session):
    info = json.loads((session / "session.json").read_text())
    assert info["sitl"] == 3 and info["video"] and info["blimps"] == [1, 2, 3]
    frames = [json.loads(x) for x in (session / "frames.jsonl").read_text().splitlines()]
    video = list(VideoReader(session / "video"))
    # every processed frame was recorded (the camera threads record what they read; the loop
    # takes the newest, so a few recorded frames may never have been processed)
    recorded = {(f.observer, f.seq) for f in video}
    assert {(x["observer"], x["seq"]) for x in frames} <= recorded
    assert len(frames) > 0.8 * 3 * 30 * FLY_S * 0.8
    assert all(f.jpeg.startswith(b"\xff\xd8") and f.jpeg.endswith(b"\xff\xd9") for f in video)
    # the recorded capture time is the one the pipeline used (frames.jsonl rounds it to 1 us)
    by_key = {(f.observer, f.seq): f for f in video}
    assert all(abs(by_key[(x["observer"], x["seq"])].captured_s - x["captured_s"]) <= 1e-6
               for x in frames)
    offsets = [x["tlog_bytes"] for x in frames]
    assert offsets == sorted(offsets) and offsets[-1] <= (session / "session.tlog").stat().st_size


@needs_firmware
def test_replay_gives_the_live_detections_and_estimates(session, tmp_path):
    from tools.blimp_log.replay import replay

    t = time.perf_counter()
    report = replay(session, tmp_path / "replay")
    wall = time.perf_counter() - t
    print(report.text(), f"(wall {wall:.1f} s)")
    assert report.frames > 100 and report.missing_video == 0
    assert report.identical == report.replayed == report.frames, report.first_mismatch
    assert report.steps >= 0.9 * 20 * FLY_S
    # the tracks and the layout: the same records to the bit (float32; a live tick runs at its
    # tlog stamp's time, which is all the replay knows of it)
    for kind in ("d", "psi", "lx", "ly", "lh"):
        assert report.max_abs[kind] == 0.0, report.max_abs
    assert report.flag_mismatches == {} and report.missing_records == 0
    # replay.tlog is the live tlog with the replayed estimate records: the same records, in
    # the same order, readable by the log tools
    live = [(r.t_us, r.msg.get_type()) for r in TlogReader(session / "session.tlog")]
    again = [(r.t_us, r.msg.get_type()) for r in TlogReader(tmp_path / "replay" / "replay.tlog")]
    assert again == live
    lines = (tmp_path / "replay" / "frames.jsonl").read_text().splitlines()
    assert len(lines) == report.replayed
    # blimp-log plot draws the replayed estimates (its follower figure reads d_ and psi_;
    # without them it notes "no follower estimates")
    from tests.tools.conftest import run_cli
    from tests.tools.test_plot import plot_notes
    res = run_cli("plot", tmp_path / "replay" / "replay.tlog", "-o", tmp_path / "plots")
    assert res.rc == 0, res.err
    assert plot_notes(res)["follower"] == ""


@needs_firmware
def test_damaged_latency_records_are_skipped_and_counted(session, tmp_path):
    """A "lat_" record that names no blimp of the session, or carries no latency (NaN, < 0),
    is counted and left out of the own-motion model (Pipeline.set_latency refuses a value that
    is not a latency too: test_delay); the replay still remakes every other record to the
    bit and copies the damaged records as they were."""
    import shutil

    import mavlink_dialect
    from groundstation.config import sitl_config
    from tools.blimp_log.replay import replay

    copy = tmp_path / "session"
    shutil.copytree(session, copy)
    dialect = mavlink_dialect.load()
    mav = dialect.MAVLink(None, srcSystem=sitl_config(3).gcs_sysid)
    last = list(TlogReader(copy / "session.tlog"))[-1].t_us
    bad = [(b"lat_x", 0.2), (b"lat_9", 0.2), (b"lat_", 0.2), (b"lat_2", math.nan),
           (b"lat_2", -1.0), (b"lat_\xd9\xa3", 0.2), (b"lat_\xff", 0.2)]
    with open(copy / "session.tlog", "ab") as f:
        for k, (name, value) in enumerate(bad + [(b"lat_2", 0.3)]):
            msg = dialect.MAVLink_named_value_float_message(0, name, value)
            f.write((last + 1000 * (k + 1)).to_bytes(8, "big") + bytes(msg.pack(mav)))
            mav.seq = (mav.seq + 1) % 256
    report = replay(copy, tmp_path / "replay")
    assert report.bad_records == len(bad)
    assert f"{len(bad)} damaged latency records skipped" in report.text()
    assert report.identical == report.replayed == report.frames
    assert report.flag_mismatches == {} and report.missing_records == 0
    assert all(report.max_abs[kind] == 0.0 for kind in ("d", "psi", "lx", "ly", "lh"))
    # the records are copied as they were
    tail = [r.msg.get_msgbuf() for r in TlogReader(tmp_path / "replay" / "replay.tlog")]
    assert tail[-len(bad) - 1:] == [r.msg.get_msgbuf() for r in
                                    TlogReader(copy / "session.tlog")][-len(bad) - 1:]


@needs_firmware
def test_replay_from_the_command_line_and_its_errors(session, tmp_path, capsys):
    from tools.blimp_log.cli import main

    assert main(["replay", str(session), "-q", "-o", str(tmp_path / "r"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["identical"] == out["replayed"] > 100 and out["speed"] > 0
    # the same folder again: replay.tlog is there, nothing is overwritten
    assert main(["replay", str(session), "-q", "-o", str(tmp_path / "r")]) == 2
    assert "exists: give another --out" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "nowhere")]) == 2
    assert "no such folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["replay", str(tmp_path / "empty")]) == 2
    assert "is not a recorded session: no session.json" in capsys.readouterr().err
