"""The CLI's contract (docs/design.md, "The command line and headless contracts"): PRED.csv
columns, stage dumps, and bad input refused with one clear line, a non-zero exit and no output file
left behind."""
import csv

import pytest

from conftest import ROOT, model_text, real_clip, run_sasl

MODEL = ROOT / "models" / "default.saslmodel"
COLUMNS = ["frame", "face_x", "face_y", "face_w", "face_h", "moving_pixels", "processed", "right_cell", "left_cell"]


def assert_refused(result, out, *words):
    assert result.returncode not in (0, -6, -11), result  # an error, not success or a crash
    lines = [l for l in result.stderr.splitlines() if l.strip()]
    assert len(lines) == 1, f"want one line on stderr, got: {result.stderr!r}"
    for w in words:
        assert w in lines[0], lines[0]
    assert not out.exists(), f"{out} left behind"
    assert not list(out.parent.glob(out.name + ".tmp*")), "temporary file left behind"


def test_predict_real_clip_writes_contract_columns(sasl_bin, tmp_path):
    out = tmp_path / "p.csv"
    r = run_sasl("predict", real_clip("sgbfss_signer_640x480.mp4"), "--model", MODEL, "--out", out)
    assert "faces found" in r.stdout
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 133
    assert list(rows[0].keys())[: len(COLUMNS)] == COLUMNS
    assert [int(r["frame"]) for r in rows] == list(range(133))
    faces = sum(1 for r in rows if r["face_w"])
    assert faces >= 0.95 * 133
    for row in rows:
        if row["processed"] == "1":
            assert 1 <= int(row["right_cell"]) <= 168 and 1 <= int(row["left_cell"]) <= 168
        else:
            assert row["right_cell"] == "" and row["left_cell"] == ""


@pytest.mark.parametrize("preset", ["mod", "orig"])
def test_thesis_presets_run(sasl_bin, tmp_path, preset):
    out = tmp_path / "p.csv"
    r = run_sasl("predict", real_clip("asl_soup_320x240.mp4"), "--model", MODEL, "--out", out, "--preset", preset)
    assert f"preset {preset}" in r.stdout
    assert len(list(csv.DictReader(out.open()))) == 41


def test_dump_stages_writes_every_stage(sasl_bin, tmp_path):
    run_sasl("extract", real_clip("sgbfss_signer_640x480.mp4"), "--dump-stages", tmp_path, "--frames", "30,60")
    names = sorted(p.name for p in tmp_path.glob("*.png"))
    for frame in (30, 60):
        for stage in ("1_face", "2_skin", "3_motion", "4_moving_skin", "5_cleaned", "6_features"):
            assert f"frame_{frame:06d}_{stage}.png" in names


@pytest.mark.parametrize("kind", ["missing", "empty", "text", "folder"])
def test_bad_video_refused(sasl_bin, tmp_path, kind):
    video = tmp_path / "bad.mp4"
    if kind == "empty":
        video.write_bytes(b"")
    elif kind == "text":
        video.write_text("not a video\n")
    elif kind == "folder":
        video.mkdir()
    out = tmp_path / "p.csv"
    r = run_sasl("predict", video, "--model", MODEL, "--out", out, check=False)
    assert_refused(r, out, "bad.mp4")


def test_existing_output_kept_when_input_is_bad(sasl_bin, tmp_path):
    out = tmp_path / "p.csv"
    out.write_text("the user's earlier result\n")
    r = run_sasl("predict", tmp_path / "missing.mp4", "--model", MODEL, "--out", out, check=False)
    assert r.returncode != 0
    assert out.read_text() == "the user's earlier result\n"


@pytest.mark.parametrize("kind", ["missing", "garbage", "truncated", "future"])
def test_bad_model_refused(sasl_bin, tmp_path, kind):
    model = tmp_path / "m.saslmodel"
    if kind == "garbage":
        model.write_bytes(b"\x00\x01garbage" * 100)
    elif kind == "truncated":
        model.write_bytes(MODEL.read_bytes()[: MODEL.stat().st_size // 2])
    elif kind == "future":
        data = model_text(MODEL)
        first, rest = data.split(b"\n", 1)
        model.write_bytes(b"SASLMODEL 99\n" + rest)
    out = tmp_path / "p.csv"
    r = run_sasl("predict", real_clip("asl_soup_320x240.mp4"), "--model", model, "--out", out, check=False)
    assert_refused(r, out, "m.saslmodel")
    if kind == "future":
        assert "99" in r.stderr


def test_mismatched_model_refused(sasl_bin, tmp_path):
    out = tmp_path / "p.csv"
    r = run_sasl("predict", real_clip("asl_soup_320x240.mp4"), "--model", MODEL, "--out", out,
                 "--set", "feature_width=20", check=False)
    assert_refused(r, out, "features")


@pytest.mark.parametrize("content,words", [
    ("frame,x\n0,1\n", ["line 1"]),
    ("frame,right_x,right_y,left_x,left_y\n0,10,20,30\n", ["line 2"]),
    ("frame,right_x,right_y,left_x,left_y\n0,10,abc,30,40\n", ["line 2", "abc"]),
    ("", ["empty"]),
])
def test_malformed_labels_refused(sasl_bin, tmp_path, content, words):
    labels = tmp_path / "labels.csv"
    labels.write_text(content)
    out = tmp_path / "m.saslmodel"
    r = run_sasl("train", "--data", real_clip("asl_soup_320x240.mp4"), labels, "--out", out, check=False)
    assert_refused(r, out, "labels.csv", *words)


def test_unknown_option_is_a_usage_error(sasl_bin, tmp_path):
    r = run_sasl("predict", "x.mp4", "--modle", "m", check=False)
    assert r.returncode == 2 and "unknown option --modle" in r.stderr


# `sasl bench` (docs/design.md, "Measuring"): per-stage and end-to-end figures, the machine, JSON.

BENCH_STAGES = ["decode", "face", "skin", "motion", "morphology", "align_resize", "svm"]


@pytest.mark.parametrize("mode", ["--preload", "--stream"])
def test_bench_prints_tables_and_writes_json(sasl_bin, tmp_path, mode):
    import json
    out = tmp_path / "bench.json"
    clip = real_clip("asl_soup_320x240.mp4")
    r = run_sasl("bench", clip, "--model", MODEL, "--preset", "orig,mod", "--repeat", "1", mode, "--json", out)
    for part in ("machine:", "Table 5.3", "Table 6.6", "face detection", "background subtraction", "align + resize",
                 "SVM (both wrists)", "mod/orig", "baseline: libsvm svm_predict", "ours: batched SVM (CPU)"):
        assert part in r.stdout, part
    data = json.loads(out.read_text())
    assert not list(tmp_path.glob("bench.json.tmp*"))
    assert data["machine"]["cores"] >= 1 and data["machine"]["cpu"]
    assert data["machine"]["cpu"] in r.stdout
    assert data["backend"] == "cpu" and data["machine"]["cuda_device"] is None
    assert data["mode"] == mode[2:] and data["repeat"] == 1 and data["presets"] == ["orig", "mod"]
    assert [run["preset"] for run in data["runs"]] == ["orig", "mod"]
    for run in data["runs"]:
        assert run["frames"] == 41 and run["video"] == str(clip)
        e = run["end_to_end"]
        assert e["mean_fps"] > 0 and 0 < e["min_instantaneous_fps"]
        assert 0 < e["median_latency_ms"] <= e["p99_latency_ms"] <= e["max_latency_ms"]
        for stage in BENCH_STAGES:
            assert run["stages"][stage]["fps"] > 0, stage
        paths = {p["path"]: p for p in run["svm"]}
        assert paths["libsvm_predict"]["baseline"] and not paths["ours_probability"]["baseline"]
        assert paths["ours_cells"]["cells_equal"] == paths["ours_cells"]["frames"] == run["processed"]


def test_bench_without_model_has_no_svm_stage(sasl_bin, tmp_path):
    r = run_sasl("bench", real_clip("asl_soup_320x240.mp4"), "--repeat", "1")
    assert "SVM (both wrists)" not in r.stdout and "model: none" in r.stdout


@pytest.mark.parametrize("args, words", [
    (["--preload", "--stream"], "exclude each other"),
    (["--repeat", "0"], "--repeat"),
    (["--batch", "x"], "--batch"),
])
def test_bench_usage_errors(sasl_bin, tmp_path, args, words):
    r = run_sasl("bench", real_clip("asl_soup_320x240.mp4"), *args, check=False)
    assert r.returncode == 2 and words in r.stderr, r.stderr


def test_bench_bad_video_refused(sasl_bin, tmp_path):
    out = tmp_path / "bench.json"
    r = run_sasl("bench", tmp_path / "missing.mp4", "--json", out, check=False)
    assert_refused(r, out, "missing.mp4")
