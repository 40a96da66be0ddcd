"""Live analysis (sasl.LiveSession, `sasl live`): a file played as a live source, its answers
against the offline analysis, sources that end, fail or cannot be opened, dropping under load, and
no thread left running after stop."""
import os
import subprocess
import time

import numpy as np
import pytest

from conftest import ROOT, real_clip

MODEL = ROOT / "models" / "default.saslmodel"
SHORT_CLIP = "asl_soup_320x240.mp4"       # 41 frames at 29.97 frames/s
SIGNER_CLIP = "sgbfss_signer_640x480.mp4"  # 133 frames at 24.17 frames/s


@pytest.fixture(scope="module")
def model(core):
    return core.Model.load(str(MODEL))


def threads_now():
    return len(os.listdir("/proc/self/task"))


def wait_until_stopped(live, timeout=60):
    end = time.monotonic() + timeout
    while live.running and time.monotonic() < end:
        time.sleep(0.02)
    return not live.running


def test_every_frame_analysed_gives_the_offline_cells(core, model):
    """With nothing dropped (realtime off), each analysed frame's cells are the offline analysis's with
    the lead-in off (a live source has no later frames to look back from) and unprocessed frames
    holding the last cells."""
    clip = real_clip(SIGNER_CLIP)
    offline = core.analyse(str(clip), model, params={"lead_in": "false"})
    live = core.LiveSession(str(clip), model, realtime=False)
    assert wait_until_stopped(live)
    rows = live.take_results()
    stats = live.stats()
    live.stop()
    n = offline["frame_count"]
    assert [r["frame"] for r in rows] == list(range(n)) and stats["dropped"] == 0 and stats["ended"]
    assert stats["error"] == ""
    right, left = 0, 0
    for r in rows:
        f = r["frame"]
        assert r["processed"] == bool(offline["processed"][f]), f"frame {f}"
        if offline["processed"][f]:
            right, left = int(offline["right_cell"][f]), int(offline["left_cell"][f])
        assert (r["right_cell"], r["left_cell"]) == (right, left), f"frame {f}"
    assert sum(r["processed"] for r in rows) == int(np.sum(offline["processed"])) > 100


def test_a_file_plays_at_its_own_rate_and_ends(core, model):
    clip = real_clip(SHORT_CLIP)
    start = time.monotonic()
    live = core.LiveSession(str(clip), model)
    assert abs(live.fps - 29.97) < 0.1 and (live.width, live.height) == (320, 240)
    assert wait_until_stopped(live)
    took = time.monotonic() - start
    stats = live.stats()
    # 41 frames at 29.97 frames/s take 1.34 s to play: not much faster than that, whatever the machine.
    assert took >= 40 / 29.97 - 0.05, took
    assert stats["ended"] and stats["captured"] == 41
    assert stats["analysed"] + stats["dropped"] == 41
    latest = live.latest()
    assert latest["sequence"] == stats["analysed"] and latest["frame"] <= 40
    assert latest["result_time"] >= latest["capture_time"] > 0
    assert abs(core.steady_seconds() - time.monotonic()) < 0.5  # one clock for Python and the native side
    live.stop()
    live.stop()  # idempotent


def test_sources_that_cannot_be_opened(core, model, tmp_path):
    with pytest.raises(core.Error, match="not found"):
        core.LiveSession(str(tmp_path / "missing.mp4"), model)
    bad = tmp_path / "bad.mp4"
    bad.write_text("not a video\n")
    with pytest.raises(core.Error, match="bad.mp4"):
        core.LiveSession(str(bad), model)
    with pytest.raises(core.Error, match="camera 9 could not be opened"):
        core.LiveSession("9", model)
    with pytest.raises(core.Error, match="no live source"):
        core.LiveSession("", model)


def test_a_source_that_breaks_mid_take_keeps_what_was_analysed(core, model, tmp_path):
    """A file cut short in the middle of its data: the frames before the break are analysed and
    kept, and the analysis ends (an error or the end of the source), never hangs."""
    clip = real_clip(SIGNER_CLIP)
    data = clip.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])
    try:
        live = core.LiveSession(str(cut), model, realtime=False)
    except core.Error as e:  # a cut MP4 without its index may not open at all: one clear error then
        assert "cut.mp4" in str(e)
        return
    assert wait_until_stopped(live)
    stats = live.stats()
    rows = live.take_results()
    live.stop()
    assert not stats["running"]
    assert len(rows) == stats["analysed"]


def test_dropping_under_load_never_queues(core, model):
    """Analysis slower than the source (an artificial 0.1 s a frame): frames are dropped, not queued,
    so the latency stays about one frame's analysis."""
    clip = real_clip(SIGNER_CLIP)
    live = core.LiveSession(str(clip), model)
    live.set_extra_analysis_seconds(0.1)
    time.sleep(2.5)
    stats = live.stats()
    live.stop()
    assert stats["dropped"] > 10, stats
    # Every captured frame is analysed, dropped, or still in hand (the slot's and the one in analysis).
    assert 0 <= stats["captured"] - stats["analysed"] - stats["dropped"] <= 2, stats
    assert stats["latency_median_ms"] < 1000, stats  # a queue would grow to seconds


def test_start_stop_restart_leaves_no_thread(core, model):
    clip = real_clip(SIGNER_CLIP)
    core.LiveSession(str(clip), model).stop()  # OpenCV's own worker pool starts once and stays
    before = threads_now()
    for _ in range(3):
        live = core.LiveSession(str(clip), model)
        time.sleep(0.3)
        assert live.running
        live.stop()
        assert not live.running
        assert threads_now() == before, "a LiveSession thread is still running after stop"
    with core.LiveSession(str(clip), model) as live:
        time.sleep(0.2)
    assert not live.running and threads_now() == before


def test_cli_live_prints_a_line_per_second_and_writes_every_analysed_frame(sasl_bin, tmp_path):
    clip = real_clip(SHORT_CLIP)
    out = tmp_path / "live.csv"
    r = subprocess.run([str(sasl_bin), "live", str(clip), "--model", str(MODEL), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("sasl live: ") and "320x240 at 29.97 frames/s" in lines[0]
    assert any(" s: in " in line and "latency median" in line for line in lines[1:])
    assert "the source ended" in lines[-2] and lines[-1].strip() == f"wrote {out}"
    rows = out.read_text().splitlines()
    assert rows[0] == "frame,processed,face,right_cell,left_cell,right_conf,left_conf,latency_ms"
    analysed = int(lines[-2].split(" analysed")[0].split(", ")[-1])
    assert len(rows) - 1 == analysed
    bad = subprocess.run([str(sasl_bin), "live", "9", "--model", str(MODEL), "--out", str(tmp_path / "x.csv")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and bad.stderr.count("\n") == 1 and "camera 9" in bad.stderr
    assert not (tmp_path / "x.csv").exists()
