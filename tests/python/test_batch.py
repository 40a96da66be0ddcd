"""Batches of videos over several workers: `sasl batch` and headless --devices give each
video what it gets alone, in input order, name a bad video and go on. Here the workers are
CPU ones (--devices cpu --jobs 2); the same code shares videos over GPUs (tests/cpp/test_batch.cpp
runs two workers on one GPU on a GPU host)."""
import subprocess

import pytest

from conftest import ROOT, real_clip, run_sasl
from test_blender import module_env

MODEL = ROOT / "models" / "default.saslmodel"
CLIPS = ["asl_soup_320x240.mp4", "asl_football_640x360.mp4", "sgbfss_signer_640x480.mp4"]


def alone(video, tmp_path):
    out = tmp_path / "alone" / (video.stem + ".csv")
    out.parent.mkdir(exist_ok=True)
    run_sasl("predict", video, "--model", MODEL, "--out", out, "--quiet")
    return out.read_text()


@pytest.mark.slow
def test_cli_batch_matches_predict_and_names_the_bad_video(tmp_path, sasl_bin):
    videos = [real_clip(c) for c in CLIPS]
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00" * 1000)
    inputs = [videos[0], bad, videos[1], videos[2]]
    out = tmp_path / "out"
    r = run_sasl("batch", *inputs, "--model", MODEL, "--out-dir", out, "--jobs", "2", check=False)
    print(r.stdout, r.stderr)
    assert r.returncode == 1
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith(tuple(str(v) for v in inputs))]
    assert [ln.split(":")[0] for ln in lines] == [str(v) for v in inputs]  # input order
    assert "FAILED" in lines[1] and "FAILED" not in "".join(lines[:1] + lines[2:])
    assert r.stderr.strip().splitlines()[-1] == f"sasl: error: 1 of 4 videos failed: {bad}"
    for v in videos:
        assert (out / (v.stem + ".csv")).read_text() == alone(v, tmp_path), v.name
    assert not (out / "broken.csv").exists()


def test_cli_batch_refuses_bad_device_lists_and_clashing_names(tmp_path, sasl_bin):
    v = real_clip(CLIPS[0])
    for devices, words in (("0,x", "not a device index"), ("all", "CUDA")):
        r = run_sasl("batch", v, "--model", MODEL, "--out-dir", tmp_path, "--devices", devices, check=False)
        assert r.returncode != 0
        assert len(r.stderr.strip().splitlines()) == 1 and words in r.stderr, r.stderr
    twin = tmp_path / "other"
    twin.mkdir()
    (twin / v.name).write_bytes(v.read_bytes())
    r = run_sasl("batch", v, twin / v.name, "--model", MODEL, "--out-dir", tmp_path / "o", check=False)
    assert r.returncode == 2 and "would both write" in r.stderr
    assert not (tmp_path / "o").exists()  # refused before any work


@pytest.mark.blender
def test_headless_devices_batch_matches_the_one_by_one_run(tmp_path):
    videos = [real_clip(c) for c in CLIPS[:2]]
    bad = tmp_path / "bad.mp4"
    bad.write_text("not a video\n")
    runs = {}
    for name, extra in (("alone", []), ("batch", ["--devices", "cpu", "--jobs", "2"])):
        out = tmp_path / name
        r = subprocess.run(["blender", "-b", "--factory-startup", "-P", str(ROOT / "addon" / "headless.py"), "--",
                            "animate", str(videos[0]), str(bad), str(videos[1]), "--out", str(out), *extra],
                           capture_output=True, text=True, timeout=900, env=module_env())
        log = r.stdout + r.stderr
        print(log[-3000:])
        assert r.returncode == 1, log[-3000:]
        assert "Traceback" not in log
        assert "bad.mp4: FAILED" in r.stdout
        done = [ln.split(":")[0] for ln in r.stdout.splitlines() if ": " in ln and " frames, " in ln]
        assert done == [videos[0].stem, videos[1].stem]  # input order
        assert "headless: 2 of 3 videos animated" in r.stdout
        runs[name] = out
    for v in videos:
        assert (runs["batch"] / (v.stem + ".csv")).read_text() == (runs["alone"] / (v.stem + ".csv")).read_text()
        assert (runs["batch"] / (v.stem + ".blend")).stat().st_size > 0
    assert not [p for p in runs["batch"].iterdir() if ".part-" in p.name]
