"""tools/evaluate.py, the accuracy report: report files, metrics that can fail, the decoders, bad input."""
import csv
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import BUILD, ROOT, make_clip

import evaluate as ev

MODEL = ROOT / "models" / "default.saslmodel"
TOOL = ROOT / "tools" / "evaluate.py"


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    d = tmp_path_factory.mktemp("eval_clip")
    return make_clip(d, "evalclip", seed=7, frames=36)


@pytest.fixture(scope="module")
def analysed(core, clip):
    """The clip through the model once: the predictions and the face boxes they were made with."""
    model = core.Model.load(str(MODEL))
    r = core.analyse(str(clip[0]), model)
    return r, ev.faces_used(r)


def run_tool(*args):
    env = dict(os.environ, SASL_BUILD_DIR=str(BUILD))
    return subprocess.run([sys.executable, str(TOOL), *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=300)


def write_cell_labels(path, frames, right, left):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "right_cell", "left_cell"])
        w.writerows(zip(frames, right, left))


def shifted(cells, by):
    """Each cell moved `by` columns, towards the inside of the 14-column grid."""
    col, row = (np.asarray(cells) - 1) % 14, (np.asarray(cells) - 1) // 14
    col = np.where(col + by < 14, col + by, col - by)
    return row * 14 + col + 1


def test_report_files_and_figures_in_range(clip, tmp_path):
    video, labels = clip
    out = tmp_path / "report"
    r = run_tool(video, labels, "--model", MODEL, "--decoder", "none,viterbi", "--montage", "4", "--report", out)
    assert r.returncode == 0, r.stderr
    assert "Per sign (thesis Table 6.3)" in r.stdout and "Per subject (thesis Table 6.5)" in r.stdout
    assert "[1/1] evalclip default" in r.stderr  # progress on stderr
    for name in ("report.md", "report.json", "heatmap_default.png", "heatmap_default_viterbi.png",
                 "montage_default.png"):
        assert (out / name).stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.startswith(".")]  # no temporary files left
    rep = json.loads((out / "report.json").read_text())
    assert rep["configs"] == ["default", "default+viterbi"]
    for cfg in rep["configs"]:
        (row,) = rep["per_subject"][cfg]
        assert row["subject"] == "evalclip"
        assert 0 < row["processed"] <= row["frames"] == 36 and row["n"] == row["processed"]
        for w in ("right", "left", "mean", "both"):
            assert 0 <= row["exact"][w] <= row["within1"][w] <= 100
        assert row["within1"]["mean"] > 50  # the provisional model is trained on clips like this one
        assert 0 <= row["face_rate"] <= 100 and row["labelled_faces"] == 36
        hm = rep["heatmap"][cfg]["right"]
        assert len(hm["n"]) == 168 and sum(hm["n"]) == row["n"]
    import cv2
    assert cv2.imread(str(out / "montage_default.png")).shape[:2] == (34 + 240 + 30, 4 * 320)


def test_own_predictions_are_exact_and_a_two_cell_shift_is_never_within_one(core, clip, analysed, tmp_path):
    video, _ = clip
    r, used = analysed
    pf = np.flatnonzero(r["processed"])
    assert len(pf) > 10
    # Labels in pixels: the centre of the predicted cell, in the face box the frame was processed
    # with; evaluate must map them back to the same cells (as training would).
    own = tmp_path / "own.csv"
    with open(own, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "right_x", "right_y", "left_x", "left_y"])
        for i in pf:
            face = tuple(float(v) for v in used[i])
            rx, ry = core.cell_centre(int(r["right_cell"][i]), face)
            lx, ly = core.cell_centre(int(r["left_cell"][i]), face)
            w.writerow([i, rx, ry, lx, ly])
    _, rep = ev.run([str(video), str(own), "--model", str(MODEL), "--quiet"])
    (row,) = rep["per_sign"]["default"]
    assert row["n"] == len(pf)
    assert row["exact"] == {"right": 100.0, "left": 100.0, "mean": 100.0, "both": 100.0}

    one, two = tmp_path / "one.csv", tmp_path / "two.csv"
    write_cell_labels(one, pf, shifted(r["right_cell"][pf], 1), shifted(r["left_cell"][pf], 1))
    write_cell_labels(two, pf, shifted(r["right_cell"][pf], 2), shifted(r["left_cell"][pf], 2))
    _, rep = ev.run([str(video), str(one), str(video), str(two), "--model", str(MODEL), "--quiet", "--jobs", "1"])
    rows = {v["labels"]: v["presets"]["default"]["decoders"]["none"] for v in rep["videos"]}
    assert rows[str(one)]["exact"]["mean"] == 0 and rows[str(one)]["within1"]["mean"] == 100
    assert rows[str(two)]["exact"]["mean"] == 0 and rows[str(two)]["within1"]["mean"] == 0


def test_viterbi_fixes_an_isolated_flip_and_keeps_motion():
    grid = ev.Grid()
    C = grid.cells

    def peaked(cells, p=0.7):
        prob = np.full((len(cells), C), (1 - p) / (C - 1))
        prob[np.arange(len(cells)), np.asarray(cells) - 1] = p
        return prob

    hold = [50] * 12
    prob = peaked(hold)
    prob[6] = 0.3 / (C - 2)
    prob[6, 120 - 1], prob[6, 50 - 1] = 0.45, 0.25  # one frame says cell 120, far away
    raw = prob.argmax(axis=1) + 1
    assert raw[6] == 120
    assert list(ev.viterbi(prob, grid=grid, sigma=1.0)) == hold
    assert list(ev.smooth_holds(raw, window=5)) == hold
    # a steady motion of one cell per frame (along a row) is followed exactly
    motion = [29 + i for i in range(10)]
    assert list(ev.viterbi(peaked(motion), grid=grid, sigma=1.0)) == motion
    assert list(ev.smooth_holds(np.array(motion), window=5)) == motion
    # a far move after a long gap between processed frames is believed
    frames = list(range(6)) + list(range(40, 46))
    far = [30] * 6 + [150] * 6
    assert list(ev.viterbi(peaked(far, 0.5), frames=frames, grid=grid, sigma=1.0)) == far


def test_grid_and_face_helpers_match_the_module(core, analysed):
    grid = ev.Grid()
    rng = np.random.default_rng(3)
    for _ in range(300):
        face = tuple(float(v) for v in (rng.uniform(0, 500), rng.uniform(0, 300), rng.uniform(20, 200), 0))
        face = face[:3] + (face[2] * rng.uniform(0.9, 1.1),)
        x, y = rng.uniform(-300, 900, size=2)
        assert grid.pixel_to_cell(x, y, face) == core.pixel_to_cell(x, y, face)
    assert list(grid.chebyshev([1, 1, 1, 16], [2, 15, 30, 1])) == [1, 1, 2, 1]
    r, used = analysed
    assert np.array_equal(ev.faces_used(r), r["faces_used"])
    with pytest.raises(ev.EvalError, match="faces_used"):
        ev.faces_used({k: v for k, v in r.items() if k != "faces_used"})
    assert ev.face_iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(1 / 3)


def test_corpus_folder_split_and_unlabelled_videos(clip, tmp_path):
    video, labels = clip
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    for stem, subject, split, tone, sign in (("s02_Wide_1", "s02", "test", "light", "Wide"),
                                             ("s01_Bye_1", "s01", "train", "very light", "Bye")):
        shutil.copy(video, corpus / f"{stem}.mp4")
        shutil.copy(labels, corpus / f"{stem}.csv")
        (corpus / f"{stem}.json").write_text(json.dumps({"subject": subject, "split": split, "skin_tone": tone,
                                                         "sign": sign, "seed": 1}))
    (corpus / "s03_Eat_1.json").write_text(json.dumps({"subject": "s03", "split": "test", "sign": "Eat"}))  # unfinished
    out = tmp_path / "rep"
    _, rep = ev.run([str(corpus), "--model", str(MODEL), "--quiet", "--report", str(out), "--montage", "2"])
    assert [v["name"] for v in rep["videos"]] == ["s02_Wide_1"]  # the held-out subject only
    (row,) = rep["per_subject"]["default"]
    assert (row["subject"], row["split"], row["tone"]) == ("s02", "test", "light")
    assert [r["sign"] for r in rep["per_sign"]["default"]] == ["Wide"]
    md = (out / "report.md").read_text()
    assert "| s02" in md and "light" in md and "Mean over signs" in md

    out2 = tmp_path / "unlabelled"
    _, rep = ev.run(["--video", str(video), "--model", str(MODEL), "--quiet", "--report", str(out2),
                     "--montage", "3", "--decoder", "viterbi"])
    assert not rep["labelled"] and "per_sign" not in rep
    v = rep["videos"][0]["presets"]["default"]
    assert v["frames"] == 36 and 0 < v["processed"] <= 36 and v["faces_detected"] == 36
    assert (out2 / "montage_default.png").exists() and (out2 / "report.md").exists()


def test_bad_input_gives_one_line_and_exit_code_1(clip, tmp_path, capsys):
    video, labels = clip

    def fails(*args, match):
        code = ev.main([*map(str, args), "--model", str(MODEL), "--quiet"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 1 and len(err) == 1, err
        assert err[0].startswith("evaluate: error:") and match in err[0], err

    fails(tmp_path / "none.mp4", labels, match="not found")
    fails(video, tmp_path / "none.csv", match="not found")
    fails(video, labels, video, match="VIDEO LABELS pairs")
    late = tmp_path / "late.csv"
    late.write_text("frame,right_cell,left_cell\n0,5,6\n500,5,6\n")
    fails(video, late, match="another video")
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,x,y\n0,1,2\n")
    fails(video, bad, match="need columns")
    bad.write_text("frame,right_cell,left_cell\n0,5,six\n")
    fails(video, bad, match="line 2: left_cell 'six' is not a number")
    fails(video, labels, "--decoder", "kalman", match="unknown decoder")
    # the command itself: exit code 1 and one line naming the missing model
    r = run_tool(video, labels, "--model", tmp_path / "none.saslmodel")
    missing = tmp_path / "none.saslmodel"
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [f"evaluate: error: model '{missing}' not found"]
