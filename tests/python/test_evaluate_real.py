"""tools/evaluate.py --real (tools/real_eval.py): real-footage scoring with hold-last predictions, misses,
the true cell's face box, the constant-cell baseline, report files, bad input; the real clips when present."""
import csv
import json
import os
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import BUILD, REAL, ROOT, make_clip, real_missing

import evaluate as ev
import real_eval as rv

MODEL = ROOT / "models" / "default.saslmodel"
TOOL = ROOT / "tools" / "evaluate.py"
GATES = (25000, 30000, 20000, 35000)  # min_motion_pixels that leave frames unprocessed inside the clip


def run_tool(*args):
    env = dict(os.environ, SASL_BUILD_DIR=str(BUILD))
    return subprocess.run([sys.executable, str(TOOL), *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=300)


def write_labels(path, n, pos):
    """A labels CSV in the real clips' format: every frame 0..n-1, pos = {frame: {wrist: (x, y)}}, empty
    elsewhere (confidence 0 there, 0.9 where labelled)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "right_x", "right_y", "left_x", "left_y", "right_conf", "left_conf"])
        for f in range(n):
            p = pos.get(f, {})
            row = [f]
            for wr in ("right", "left"):
                row += [f"{p[wr][0]:.2f}", f"{p[wr][1]:.2f}"] if wr in p else ["", ""]
            row += [f"{0.9 if wr in p else 0:.3f}" for wr in ("right", "left")]
            w.writerow(row)


def shift(cell, by=1):
    """The cell `by` columns over, towards the inside of the 14-column grid."""
    col, row = (cell - 1) % 14, (cell - 1) // 14
    col = col + by if col + by < 14 else col - by
    return row * 14 + col + 1


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    return make_clip(tmp_path_factory.mktemp("real_eval_clip"), "realclip", seed=7, frames=36)[0]


@pytest.fixture(scope="module")
def gated(core, clip):
    """The clip analysed with a motion gate that leaves some frames inside it unprocessed: (gate, result,
    per-frame held cells {wrist: (n,)}, first processed frame, unprocessed frames after it)."""
    model = core.Model.load(str(MODEL))
    for gate in GATES:
        # lead_in off: the first frames stay unprocessed, as the scoring cases below need
        r = core.analyse(str(clip), model, params={"min_motion_pixels": str(gate), "lead_in": "false"})
        proc = np.asarray(r["processed"], dtype=bool)
        pf = np.flatnonzero(proc)
        if len(pf) < 10:
            continue
        gaps = [int(i) for i in np.flatnonzero(~proc) if i > pf[0]]
        if gaps and any(i < pf[-1] for i in gaps):
            held = {w: rv.hold_last(len(proc), pf, np.asarray(r[f"{w}_cell"])[pf]) for w in ("right", "left")}
            return gate, r, held, int(pf[0]), gaps
    pytest.fail(f"no motion gate of {GATES} leaves a frame unprocessed inside the clip")


def centre(core, cell, face):
    return core.cell_centre(int(cell), tuple(float(v) for v in face))


@pytest.mark.slow
def test_scoring_on_the_procedural_clip(core, clip, gated, tmp_path):
    gate, r, held, first, gaps = gated
    n = len(r["processed"])
    used = np.asarray(r["faces_used"])
    assert (used[:, 2] > 0).all()  # the face is found on every frame of this clip
    d = tmp_path / "real"
    (d / "labels").mkdir(parents=True)
    assert first > 0  # the first frames are unprocessed (the motion looks frames back)
    predicted = range(first, n)
    own = {f: {w: centre(core, held[w][f], used[f]) for w in ("right", "left")} for f in predicted}
    cases = {
        "own": own,  # the held predictions' cell centres: exact everywhere
        "shift": {f: {w: centre(core, shift(held[w][f]), used[f]) for w in ("right", "left")} for f in predicted},
        "empty": {f: ({"right": own[f]["right"]} if f % 2 else own[f]) for f in predicted},  # left every other frame
        "early": {**own, 0: {"right": own[first]["right"]}},  # one wrist before the first prediction
        "hold": {f: {"right": own[f]["right"]} for f in gaps},  # only unprocessed frames, at the held cell
    }
    for stem, pos in cases.items():
        shutil.copy(clip, d / f"{stem}.mp4")
        write_labels(d / "labels" / f"{stem}.csv", n, pos)
    shutil.copy(clip, d / "nolabels.mp4")
    out = tmp_path / "report"
    code, rep = ev.run(["--real", str(d), "--model", str(MODEL), "--set", f"min_motion_pixels={gate}",
                        "--set", "lead_in=false", "--quiet",
                        "--jobs", "2", "--decoder", "none,viterbi", "--report", str(out)])
    assert code == 0 and rep["skipped"] == ["nolabels"]
    clips = {c["name"]: c for c in rep["clips"]}
    assert sorted(clips) == sorted(cases)
    s = {k: c["configs"]["default"] for k, c in clips.items()}
    entries = 2 * (n - first)
    assert (s["own"]["entries"], s["own"]["exact"], s["own"]["within1"], s["own"]["misses"]) == (entries, 100, 100, 0)
    assert s["own"]["mean_distance"] == 0
    assert (s["shift"]["exact"], s["shift"]["within1"], s["shift"]["mean_distance"]) == (0, 100, 1)
    # empty entries are not scored (nor counted as misses)
    n_left = sum(1 for f in predicted if not f % 2)
    assert (s["empty"]["entries"], s["empty"]["exact"]) == (n - first + n_left, 100)
    assert s["empty"]["wrists"]["left"]["entries"] == n_left
    # a wrist labelled before the first prediction is a miss
    assert (s["early"]["entries"], s["early"]["misses"]) == (entries + 1, 1)
    assert s["early"]["exact"] == pytest.approx(100 * entries / (entries + 1))
    assert clips["early"]["configs"]["default"]["pred"]["right"][0] == 0
    # unprocessed frames are scored with the last processed frame's cell
    assert (s["hold"]["entries"], s["hold"]["exact"]) == (len(gaps), 100)
    pred = clips["hold"]["configs"]["default"]["pred"]["right"]
    processed = clips["hold"]["models"]["default"]["processed_frames"]
    for f in gaps:
        last = max(p for p in processed if p < f)
        assert pred[f] == r["right_cell"][last] and f not in processed
    assert clips["own"]["models"]["default"]["true_face_from"]["used"] == n - first
    # the files
    for name in ("report.md", "report.json", "montage_real_default.png", "montage_real_default_viterbi.png"):
        assert (out / name).stat().st_size > 0, name
    assert not [p for p in os.listdir(out) if p.startswith(".")]  # no temporary files left
    md = (out / "report.md").read_text()
    assert "| own " in md and "**Mean over clips**" in md and "Skipped (no labels): nolabels." in md
    assert "min_motion_pixels" in md and "Created " in md
    assert json.loads((out / "report.json").read_text())["configs"] == ["default", "default+viterbi"]
    mean = rep["summary"]["default"]
    assert mean["clips"] == 5 and mean["reach"] == 5  # own, shift, empty, early, hold: all within one


def test_hold_last_and_boxes():
    assert list(rv.hold_last(8, [2, 3, 6], [10, 11, 12])) == [0, 0, 10, 11, 11, 11, 12, 12]
    assert list(rv.hold_last(3, [], [])) == [0, 0, 0]
    none = (-1, -1, 0, 0)
    used = [none, none, (10, 10, 20, 20), none, (12, 10, 22, 22), none]
    boxes, src = rv.truth_boxes(used)
    assert list(src) == ["later", "later", "used", "later", "used", "earlier"]
    assert list(boxes[0]) == [10, 10, 20, 20] and list(boxes[3]) == [12, 10, 22, 22] and list(boxes[5]) == [12, 10, 22, 22]
    boxes, src = rv.truth_boxes([none] * 3)  # never a face, fallback none: no box
    assert list(src) == ["none"] * 3 and np.isnan(boxes).all()
    grid = ev.Grid()
    fb = rv.fallback_box(grid, 640, 480)
    boxes, src = rv.truth_boxes([none] * 2, fb)
    assert list(src) == ["fallback"] * 2
    assert grid.outline(fb)[:3] == pytest.approx((0, 0, 640))  # the grid spans the frame's width from the top


def test_score_and_baseline_by_hand():
    grid = ev.Grid()
    # right wrist: true cells 20, 20, 20, 50 on frames 1-4, unlabelled on 0; predictions: none on frame 1
    # (a miss), then 20 (exact), 21 (within one), 52 (two columns off)
    truth = {"right": np.array([0, 20, 20, 20, 50]), "left": np.array([0, 0, 100, 100, 0])}
    pred = {"right": np.array([0, 0, 20, 21, 52]), "left": np.array([0, 0, 100, 114, 0])}
    s = rv.score(grid, truth, pred)
    assert s["entries"] == 6 and s["misses"] == 1 and s["scored"] == 5
    assert s["exact"] == pytest.approx(100 * 2 / 6)         # right f2, left f2
    assert s["within1"] == pytest.approx(100 * 4 / 6)       # + right f3, left f3 (one row down)
    assert s["mean_distance"] == pytest.approx((0 + 1 + 2 + 0 + 1) / 5)
    # baseline: right's constant cell 20 (3 of 4), 50 is 30 cells = 2 rows + 2 columns away; left's 100
    assert (s["wrists"]["right"]["constant_cell"], s["wrists"]["left"]["constant_cell"]) == (20, 100)
    assert s["baseline_exact"] == pytest.approx(100 * 5 / 6) and s["baseline_within1"] == pytest.approx(100 * 5 / 6)
    assert rv.constant_cell([5, 7, 7, 5, 0]) == 5  # a tie: the lower cell
    # labelled without a true cell (fallback none): misses, no baseline
    s = rv.score(grid, {"right": np.array([-1, -1]), "left": np.array([0, -1])},
                 {"right": np.array([3, 3]), "left": np.array([3, 3])})
    assert (s["entries"], s["misses"], s["within1"], s["baseline_within1"], s["mean_distance"]) == (3, 3, 0, None, None)
    m = rv.summarise([{"entries": 4, "within1": 80.0, "exact": 50.0, "baseline_within1": 90.0, "baseline_exact": 60.0,
                       "mean_distance": 1.0},
                      {"entries": 2, "within1": 70.0, "exact": 10.0, "baseline_within1": 75.0, "baseline_exact": 20.0,
                       "mean_distance": 2.0},
                      {"entries": 0, "within1": None, "exact": None, "baseline_within1": None, "baseline_exact": None,
                       "mean_distance": None}])
    assert m["clips"] == 2 and m["within1"] == 75 and m["exact"] == 30 and m["baseline_within1"] == 82.5
    assert m["reach"] == 1 and m["near_baseline"] == 1  # 70 is exactly 5 below 75; 80 is 10 below 90


def test_bad_input_gives_one_line_and_exit_code_1(clip, tmp_path, capsys):
    d = tmp_path / "real"
    (d / "labels").mkdir(parents=True)
    shutil.copy(clip, d / "a.mp4")
    lab = d / "labels" / "a.csv"

    def fails(match, *extra, folder=d):
        code = ev.main(["--real", str(folder), "--model", str(MODEL), "--quiet", *map(str, extra)])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 1 and len(err) == 1, err
        assert err[0].startswith("evaluate: error:") and match in err[0], err

    fails("not found", folder=tmp_path / "none")
    fails("has labels")  # a.mp4 without labels: skipped, and then nothing is left
    lab.write_text("frame,right_x,right_y,left_x,left_y\n0,1,2,3,4\n")
    (d / "labels" / "b.csv").write_text("frame,right_x,right_y,left_x,left_y\n0,1,2,3,4\n")
    fails("have no clip")
    (d / "labels" / "b.csv").unlink()
    fails("--clips: no clip 'zz'", "--clips", "a,zz")
    lab.write_text("frame,right_x,right_y,left_x,left_y\n0,1,2,3,x4\n")
    fails("line 2: left_y 'x4' is not a number")
    lab.write_text("frame,right_x,right_y,left_x,left_y\n0,1,,3,4\n")
    fails("line 2: right_x and right_y must both be given")
    lab.write_text("frame,right_x,left_x\n0,1,2\n")
    fails("need columns")
    lab.write_text("frame,right_x,right_y,left_x,left_y\n0,1,2,3,4\n0,1,2,3,4\n")
    fails("frame 0 is labelled twice")
    lab.write_text("frame,right_x,right_y,left_x,left_y\n0,1,2,3,4\n500,1,2,3,4\n")
    fails("line 3: frame 500 but video")  # found once the video is analysed
    with pytest.raises(SystemExit) as e:  # bad usage
        ev.run(["--real", str(d), "--video", str(clip), "--model", str(MODEL)])
    assert e.value.code == 2
    capsys.readouterr()
    # the command itself (the error raised in real_eval reaches evaluate's handler)
    r = run_tool("--real", tmp_path / "none", "--model", MODEL)
    assert r.returncode == 1 and r.stderr.strip().splitlines() == [
        f"evaluate: error: real-clip folder '{tmp_path / 'none'}' not found"]
    r = run_tool("--clips", "a", "--model", MODEL)
    assert r.returncode == 2


REAL_CLIPS = ("asl_soup_320x240", "sgbfss_signer_640x480")


@pytest.mark.skipif(not all((REAL / f"{c}.mp4").is_file() and (REAL / "labels" / f"{c}.csv").is_file()
                            for c in REAL_CLIPS),
                    reason=real_missing(*(f"{c}.mp4" for c in REAL_CLIPS), *(f"labels/{c}.csv" for c in REAL_CLIPS)))
def test_real_clips(tmp_path):
    r = run_tool("--real", REAL, "--clips", ",".join(REAL_CLIPS), "--model", MODEL, "--jobs", "2",
                 "--report", tmp_path / "rep")
    assert r.returncode == 0, r.stderr
    rows = {}
    for line in r.stdout.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and (cells[0] in REAL_CLIPS or cells[0] == "**Mean over clips**") and cells[0] not in rows:
            rows[cells[0]] = cells  # the first table (the details tables follow)
    assert set(rows) == set(REAL_CLIPS) | {"**Mean over clips**"}
    for name, cells in rows.items():
        figures = [float(c) for c in cells[-3:]]  # within one, exact, constant baseline
        assert all(0 <= v <= 100 for v in figures), (name, cells)
        assert figures[1] <= figures[0]
    for name in REAL_CLIPS:
        assert re.search(rf"\[\d/2\] {name} default: \d+ frames", r.stderr)
    assert (tmp_path / "rep" / "montage_real_default.png").stat().st_size < 5_000_000
