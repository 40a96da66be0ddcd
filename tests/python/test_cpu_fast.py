"""The CPU backend's optimised path against the plain per-frame OpenCV path
(`--set plain=true`) through the CLI: the same PRED.csv on a generated clip for every preset, the
bench's plain baseline beside the optimised figures, and the speed switches in `sasl params`."""
import csv
import json
import subprocess
import sys

import pytest

from conftest import ROOT, run_sasl

MODEL = ROOT / "models" / "default.saslmodel"


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["default", "mod", "orig"])
def test_predictions_equal_the_plain_paths(sasl_bin, clips, tmp_path, preset):
    video, _ = clips["test"]
    fast, plain = tmp_path / "fast.csv", tmp_path / "plain.csv"
    run_sasl("predict", video, "--model", MODEL, "--preset", preset, "--out", fast, "--quiet")
    run_sasl("predict", video, "--model", MODEL, "--preset", preset, "--set", "plain=true", "--out", plain, "--quiet")
    a, b = read_rows(fast), read_rows(plain)
    assert len(a) == len(b) > 0
    faces = sum(x[k] == y[k] for x, y in zip(a, b) for k in ("face_x", "face_y", "face_w", "face_h")) // 4
    cells = sum(x["right_cell"] == y["right_cell"] and x["left_cell"] == y["left_cell"] for x, y in zip(a, b))
    print(f"[fast-vs-plain] {video.name} {preset}: {len(a)} frames, faces equal {faces}/{len(a)}, "
          f"cells equal {cells}/{len(a)} ({100.0 * cells / len(a):.2f}%)")
    assert cells >= 0.999 * len(a)
    # Where both used the same face, everything else is the same too.
    for x, y in zip(a, b):
        if all(x[k] == y[k] for k in ("face_x", "face_y", "face_w", "face_h")):
            assert x == y


@pytest.mark.slow
def test_bench_prints_the_plain_baseline(sasl_bin, clips, tmp_path):
    video, _ = clips["test"]
    out = tmp_path / "bench.json"
    r = run_sasl("bench", video, "--model", MODEL, "--repeat", "1", "--json", out)
    assert "Baseline: the plain per-frame OpenCV pipeline" in r.stdout
    assert "speed-up" in r.stdout and "answers equal to the plain path's" in r.stdout
    data = json.loads(out.read_text())
    assert [run["preset"] for run in data["plain_runs"]] == [run["preset"] + " plain" for run in data["runs"]]
    run, plain = data["runs"][0], data["plain_runs"][0]
    assert plain["batch"] == 1 and plain["end_to_end"]["mean_fps"] > 0
    versus = run["versus_plain"]
    assert versus["frames"] == run["frames"] and versus["cells_equal"] >= 0.999 * run["frames"]
    # --no-baselines leaves the plain runs out.
    r = run_sasl("bench", video, "--repeat", "1", "--no-baselines")
    assert "Baseline: the plain" not in r.stdout


def test_params_lists_the_speed_switches(sasl_bin):
    out = run_sasl("params").stdout
    for name in ("plain", "threads", "face_track", "face_track_margin", "face_track_size", "face_track_every"):
        assert any(line.split()[:1] == [name] for line in out.splitlines()), name
    r = run_sasl("params", "--set", "threads=-1", check=False)
    assert r.returncode != 0 and "threads" in r.stderr


@pytest.mark.slow
def test_compare_paths_counts_equal_answers(clips, tmp_path):
    """tools/compare_paths.py (the corpus-wide equivalence measure) on a clip: every frame equal."""
    video, _ = clips["test"]
    tool = ROOT / "tools" / "compare_paths.py"
    r = subprocess.run([sys.executable, str(tool), str(video), "--jobs", "1"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 video, 120 frames: cells equal on 120 (100.00 %)" in r.stdout and "bar 99.9 %: met" in r.stdout
    # A narrow face search given to both paths: still the same answers.
    r = subprocess.run([sys.executable, str(tool), str(video), "--jobs", "1", "--set", "face_track_margin=0.1",
                        "--set", "face_track_size=1.15"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "cells equal on 120 (100.00 %)" in r.stdout, r.stdout + r.stderr
    # Bad arguments: one line, exit 2, before any work.
    for args in ([], [str(tmp_path / "missing.mp4")], [str(video), "--min", "120"], [str(video), "--jobs", "0"],
                 [str(video), "--set", "face_track_margin"], [str(video), "--set", "plain=true"],
                 [str(video), "--set", "face_track_margin=wide"]):
        r = subprocess.run([sys.executable, str(tool), *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and r.stderr.strip(), (args, r.stderr)
