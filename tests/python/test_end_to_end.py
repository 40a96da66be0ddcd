"""Train on one procedural clip, predict on another with different motion: within one cell on at
least 90% of the processed frames. Labels are exact because the clips are drawn with known wrists."""
import csv

import pytest

from conftest import run_sasl
from sasltools.grid import GRID


def cell_of(x, y, face):
    """(row, column) of the grid cell under a pixel."""
    col, row = GRID.col_row_of(GRID.pixel_to_cell(x, y, face))
    return row, col


def test_train_then_predict_on_other_motion(sasl_bin, clips, tmp_path):
    train_video, train_labels = clips["train"]
    test_video, test_labels = clips["test"]
    model = tmp_path / "m.saslmodel"
    feats = tmp_path / "train.saslfeat"
    run_sasl("extract", train_video, "--out", feats)
    run_sasl("train", "--data", feats, train_labels, "--out", model, "--no-probability", "--quiet")  # thesis C and gamma
    pred = tmp_path / "p.csv"
    run_sasl("predict", test_video, "--model", model, "--out", pred)

    truth = {int(r["frame"]): r for r in csv.DictReader(test_labels.open())}
    exact = near = total = 0
    for r in csv.DictReader(pred.open()):
        if r["processed"] != "1":
            continue
        t = truth[int(r["frame"])]
        face = tuple(float(r[k]) for k in ("face_x", "face_y", "face_w", "face_h")) if r["face_w"] else None
        if face is None:
            continue
        for side in ("right", "left"):
            want = cell_of(float(t[f"{side}_x"]), float(t[f"{side}_y"]), face)
            col, row = GRID.col_row_of(int(r[f"{side}_cell"]))
            got = (row, col)
            total += 1
            exact += got == want
            near += abs(got[0] - want[0]) <= 1 and abs(got[1] - want[1]) <= 1
    assert total >= 100, f"only {total} wrist predictions on processed frames"
    print(f"exact {100 * exact / total:.1f}%, within one cell {100 * near / total:.1f}% of {total}")
    assert near / total >= 0.90


@pytest.mark.slow
def test_kept_every_records_the_difference_span_that_looks_as_far_back_on_the_whole_video(sasl_bin, clips, tmp_path):
    # Features of a clip that keeps every third frame: the same SVMs, the model records diff_span x 3.
    train_video, train_labels = clips["train"]
    feats = tmp_path / "train.saslfeat"
    run_sasl("extract", train_video, "--out", feats)
    plain, kept = tmp_path / "plain.saslmodel", tmp_path / "kept.saslmodel"
    common = ["--data", feats, train_labels, "--no-probability", "--quiet", "--every", "3", "--info", "same"]
    run_sasl("train", *common, "--out", plain)
    run_sasl("train", *common, "--out", kept, "--kept-every", "3")
    a, b = plain.read_text().splitlines(), kept.read_text().splitlines()
    differ = [(x, y) for x, y in zip(a, b) if x != y]
    assert len(a) == len(b) and differ == [("extraction.diff_span=2", "extraction.diff_span=6")], differ[:5]
    for bad in ("0", "2.5", "x", "101"):
        r = run_sasl("train", *common, "--out", tmp_path / "bad.saslmodel", "--kept-every", bad, check=False)
        assert r.returncode == 2 and r.stderr.startswith("sasl: --kept-every") and r.stderr.count("\n") == 1, r.stderr
        assert not (tmp_path / "bad.saslmodel").exists()
