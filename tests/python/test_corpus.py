"""The synthetic signer corpus generator (corpus/): one very short clip rendered in Blender, checked for
files, labels and a face the Viola-Jones cascade finds; plus the subjects table and the sign
trajectories, which need no Blender."""
import csv
import json
import math
import os
import random
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

CORPUS = ROOT / "corpus"
RENDER = CORPUS / "render_sign.py"
CASCADE = "/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml"
sys.path.insert(0, str(CORPUS))

SUBJECT, SIGN, SEED = "s05", "Wide", 7
FRAMES, WIDTH, HEIGHT = 20, 320, 240


def render(out, *extra):
    if not shutil.which("blender"):
        pytest.fail("blender not installed (the README's test command installs it)")
    cmd = ["blender", "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(RENDER), "--", *map(str, extra)]
    if out is not None:
        cmd += ["--out", str(out)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    out = tmp_path_factory.mktemp("corpus")
    r = render(out, "--subject", SUBJECT, "--sign", SIGN, "--seed", SEED, "--frames", FRAMES, "--width", WIDTH,
               "--height", HEIGHT, "--fps", 15)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    stem = out / f"{SUBJECT}_{SIGN}_{SEED}"
    return out, stem


def labels(stem):
    with open(f"{stem}.csv") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.blender
def test_files_exist_and_nothing_temporary_is_left(clip):
    out, stem = clip
    for ext in (".mp4", ".csv", ".json"):
        assert os.path.getsize(f"{stem}{ext}") > 0
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{stem.name}{e}" for e in (".csv", ".json", ".mp4"))
    meta = json.loads(open(f"{stem}.json").read())
    assert (meta["subject"], meta["sign"], meta["seed"], meta["fps"]) == (SUBJECT, SIGN, SEED, 15)
    assert (meta["width"], meta["height"], meta["frames"]) == (WIDTH, HEIGHT, FRAMES)
    assert meta["split"] == "train"


@pytest.mark.blender
def test_one_label_row_per_frame_and_per_decoded_frame(clip):
    cv2 = pytest.importorskip("cv2")
    _, stem = clip
    rows = labels(stem)
    assert list(rows[0].keys()) == ["frame", "right_x", "right_y", "left_x", "left_y", "face_x", "face_y", "face_w",
                                    "face_h"]
    assert [int(r["frame"]) for r in rows] == list(range(FRAMES))
    cap = cv2.VideoCapture(f"{stem}.mp4")
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        assert frame.shape[:2] == (HEIGHT, WIDTH)
        n += 1
    assert n == FRAMES


@pytest.mark.blender
def test_labels_are_inside_the_frame(clip):
    _, stem = clip
    for r in labels(stem):
        for side in ("right", "left"):
            assert 0 <= float(r[side + "_x"]) < WIDTH and 0 <= float(r[side + "_y"]) < HEIGHT, r
        x, y, w, h = (float(r[k]) for k in ("face_x", "face_y", "face_w", "face_h"))
        assert 0 <= x and 0 <= y and x + w <= WIDTH and y + h <= HEIGHT and w > 20 and h > 20, r


@pytest.mark.blender
def test_the_face_is_found_in_most_frames_where_the_label_says(clip):
    cv2 = pytest.importorskip("cv2")
    if not os.path.exists(CASCADE):
        pytest.skip(f"{CASCADE} missing")
    _, stem = clip
    rows = labels(stem)
    det = cv2.CascadeClassifier(CASCADE)
    cap = cv2.VideoCapture(f"{stem}.mp4")
    found = near = 0
    for r in rows:
        ok, frame = cap.read()
        assert ok
        faces = det.detectMultiScale(cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY), 1.1, 3, minSize=(20, 20))
        if len(faces):
            found += 1
            x, y, w, h = max(faces, key=lambda b: b[2] * b[3])
            lx, ly, lw, lh = (float(r[k]) for k in ("face_x", "face_y", "face_w", "face_h"))
            # the detection's centre lies inside the labelled box and the sizes agree within 30 %
            near += (lx <= x + w / 2 <= lx + lw and ly <= y + h / 2 <= ly + lh and 0.7 < w / lw < 1.3)
    assert found >= 0.9 * FRAMES, f"face found in {found} of {FRAMES} frames"
    assert near >= 0.9 * found


@pytest.mark.blender
def test_the_signers_right_wrist_is_on_the_images_left(clip):
    _, stem = clip
    rows = labels(stem)
    right_left = sum(float(r["right_x"]) < WIDTH / 2 for r in rows)
    left_left = sum(float(r["left_x"]) < WIDTH / 2 for r in rows)
    assert right_left > left_left
    # Wide raises both hands away from the sides: somewhere in the clip they are far apart
    assert max(float(r["left_x"]) - float(r["right_x"]) for r in rows) > 0.4 * WIDTH


@pytest.mark.blender
def test_keeping_every_third_frame_gives_every_third_label_of_the_full_clip(clip, tmp_path):
    cv2 = pytest.importorskip("cv2")
    _, stem = clip
    r = render(tmp_path, "--subject", SUBJECT, "--sign", SIGN, "--seed", SEED, "--frames", FRAMES, "--width", WIDTH,
               "--height", HEIGHT, "--fps", 15, "--keep-every", 3, "--quiet")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    thin = tmp_path / stem.name
    kept = list(range(0, FRAMES, 3))
    meta = json.loads(open(f"{thin}.json").read())
    assert (meta["fps"], meta["source_fps"], meta["keep_every"], meta["frames"]) == (5, 15, 3, len(kept))
    full, part = labels(stem), labels(thin)
    assert [int(r["frame"]) for r in part] == list(range(len(kept)))
    for n, i in enumerate(kept):
        assert {k: v for k, v in part[n].items() if k != "frame"} == {k: v for k, v in full[i].items() if k != "frame"}
    cap = cv2.VideoCapture(f"{thin}.mp4")
    assert round(cap.get(cv2.CAP_PROP_FPS)) == 5
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == len(kept)


@pytest.mark.blender
def test_bad_arguments_give_one_line_and_exit_1(tmp_path):
    r = render(tmp_path / "x", "--subject", "nobody", "--sign", "Wide", "--seed", 1)
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("render_sign:")]
    assert len(lines) == 1 and "unknown subject" in lines[0], r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert not (tmp_path / "x").exists()


@pytest.mark.blender
def test_background_objects_stay_behind_the_body(tmp_path):
    """Every part of every clutter object lies behind the avatar's back, also for scenes whose drawn
    object would reach in front of the face (s11_Cracker_2's turned panel, s11_Away_1's rod) or whose
    wall is too near to move it back (s11_Cracker_1)."""
    import render_sign
    jobs = ["s11,Cracker,2", "s11,Away,1", "s11,Cracker,1", "s05,Wide,3", "s20,Run,2", "s31,Free,1"]
    out = tmp_path / "probe.json"
    cmd = ["blender", "-b", "--factory-startup", "--python-exit-code", "1", "-P",
           str(ROOT / "tests" / "python" / "corpus_clutter_probe.py"), "--", str(out), *jobs]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    scenes = json.loads(out.read_text())
    assert sum(len(s["clutter_front"]) for s in scenes.values()) > 20
    assert scenes["s11,Cracker,2"]["refitted"] > 0 and scenes["s11,Cracker,1"]["wall"] < 0.7
    for job, s in scenes.items():
        assert s["body_back"] < render_sign.BODY_CLEARANCE_M, job
        for front in s["clutter_front"]:
            assert front >= render_sign.BODY_CLEARANCE_M - 1e-4, (job, front)
            assert front < s["wall"], (job, front)          # in front of the wall, not hidden behind it


def test_make_corpus_renders_only_the_named_videos(tmp_path):
    cmd = [sys.executable, str(CORPUS / "make_corpus.py"), "--out", str(tmp_path / "c"), "--subjects", "s11",
           "--dry-run", "--force", "--videos"]
    r = subprocess.run(cmd + ["s11_Cracker_2,s11_Free_1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert [ln.split()[0] for ln in r.stdout.splitlines() if ln.startswith("  ")] == ["s11_Cracker_2", "s11_Free_1"]
    listed = tmp_path / "list.txt"
    listed.write_text("s11_Away_1\n\ns11_Nope_1\ns12_Away_1\n")
    r = subprocess.run(cmd + [f"@{listed}"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert "2 named video(s) not in the plan" in r.stderr and "s11_Nope_1" in r.stderr, r.stderr
    r = subprocess.run(cmd + [f"@{tmp_path / 'missing.txt'}"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "cannot read the video list" in r.stderr, r.stderr


# ---------------------------------------------------------------------------------------------
# no Blender needed

def test_subjects_hold_out_light_and_dark_skin():
    import subjects
    assert len(subjects.SUBJECTS) >= 8
    held = subjects.held_out()
    assert len(held) >= 2 and set(held) | set(subjects.subject_ids("train")) == set(subjects.SUBJECTS)

    def lightness(rgb):
        return 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2]

    tones = sorted(lightness(d["skin"]) for d in subjects.SUBJECTS.values())
    held_tones = [lightness(subjects.get(s)["skin"]) for s in held]
    assert max(held_tones) > tones[len(tones) // 2] > min(held_tones)   # one lighter, one darker than the median
    train_tones = [lightness(subjects.get(s)["skin"]) for s in subjects.subject_ids("train")]
    assert min(train_tones) < 70 and max(train_tones) > 200              # training spans very dark to very light
    for d in subjects.SUBJECTS.values():
        for shirt, sleeve, trousers in d["outfits"]:
            assert shirt in subjects.COLOURS and trousers in subjects.COLOURS and sleeve in subjects.SLEEVES


def test_every_sign_stays_reachable_away_from_the_face_and_inside_the_grid():
    import signs
    assert len(signs.SIGNS) == 14
    for sign in signs.ALL:
        for seed in range(20):
            perf = signs.perform(sign, random.Random(f"{sign}{seed}"), {"speed": 1.1, "amplitude": 1.12})
            frames = signs.natural_frames(perf, 15, random.Random(seed))
            assert signs.MIN_FRAMES_15 <= frames <= signs.MAX_FRAMES_15
            perf.fit(frames / 15.0, random.Random(seed))
            for i in range(frames):
                right, left = perf.at(i / 15.0)
                for p, sx in ((right, -1.0), (left, 1.0)):
                    shoulder = (sx * -signs.SHOULDER_R[0], signs.SHOULDER_R[1], signs.SHOULDER_R[2])
                    assert math.dist(p, shoulder) < signs.REACH + 0.45, (sign, seed, i, p)
                    assert -3.9 < p[0] < 3.9 and -5.0 < p[2] < 1.6, (sign, seed, i, p)
                    assert not (abs(p[0]) < 0.7 and p[2] > -0.9 and p[1] < -0.3), (sign, seed, i, p)  # not over the face


def test_one_handed_signs_move_the_right_hand_and_left_moves_the_left():
    import signs

    def travel(perf, k):
        pts = [perf.at(t / 30.0)[k] for t in range(int(perf.duration * 30))]
        return sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))

    for sign in ("Away", "Bye", "Light", "Right", "We", "Why"):
        perf = signs.perform(sign, random.Random(1))
        assert travel(perf, 0) > 2.0 * travel(perf, 1), sign
    perf = signs.perform("Left", random.Random(1))
    assert travel(perf, 1) > 2.0 * travel(perf, 0)


@pytest.mark.blender
def test_the_real_look_frames_tighter_keeps_sleeves_long_and_the_head_larger(tmp_path):
    """--look real: the picture's bottom edge 2.5-3.5 detector-box widths below the face centre (the
    labelled face box stands in for the detector's: 1.2 x it), the head scaled up, and the sleeves to
    the wrist on most videos, against the standard look of the same video."""
    frames = 6
    metas = {}
    for look in ("standard", "real"):
        out = tmp_path / look
        r = render(out, "--subject", "s07", "--sign", "Why", "--seed", 101, "--frames", frames, "--width", 320,
                   "--height", 240, "--fps", 30, "--look", look, "--quiet")
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        stem = out / "s07_Why_101"
        metas[look] = json.loads(open(f"{stem}.json").read())["params"], labels(stem)
    (std, std_rows), (real, real_rows) = metas["standard"], metas["real"]
    assert real["look"] == "real" and std["look"] == "standard"
    assert 1.15 <= real["head_scale"] <= 1.3 and "head_scale" not in std

    def below_in_boxes(rows):
        r = rows[0]
        box_w = 1.2 * float(r["face_w"])
        return (240 - (float(r["face_y"]) + float(r["face_h"]) / 2)) / box_w

    assert 2.3 <= below_in_boxes(real_rows) <= 3.7, below_in_boxes(real_rows)
    assert below_in_boxes(std_rows) > below_in_boxes(real_rows)
    sleeves = [json.loads(open(p).read())["params"]["outfit"]["sleeve"] for p in (tmp_path / "real").glob("*.json")]
    assert sleeves  # the outfit is recorded; most real-look videos get sleeves to the wrist (plan-wide share)
    import subjects
    assert subjects.SLEEVES["wrist"] > subjects.SLEEVES["long"]


def test_real_look_free_motion_stays_in_the_signing_space_clear_of_the_face():
    """Free under --look real (signs._signing_motion): every wrist reachable and hardly ever in front of
    the face; more of the time in the signing space (chest to chin height) than the standard Free
    motion's spread over everything the arm can reach; the standard Free motion is unchanged."""
    import signs
    in_space = {"standard": [], "real": []}
    near_face = []
    for seed in range(12):
        for look in ("standard", "real"):
            perf = signs.perform("Free", random.Random(seed), {"speed": 1.0, "amplitude": 1.0}, look)
            for k in range(int(perf.duration * 20)):
                for side, p in zip((-1.0, 1.0), perf.at(k / 20.0)):
                    if look == "real":
                        near_face.append(signs._near_face(p))
                    shoulder = (signs.SHOULDER_R[0] * -side, signs.SHOULDER_R[1], signs.SHOULDER_R[2])
                    assert math.dist(p, shoulder) <= signs.REACH + 0.3, (look, seed, p)
                    in_space[look].append(-3.3 <= p[2] <= -0.5 and abs(p[0]) <= 2.6)
    share = {look: sum(v) / len(v) for look, v in in_space.items()}
    assert sum(near_face) / len(near_face) < 0.02   # only the smooth drift reaches in, and the ceiling holds it
    assert share["real"] > 0.6 and share["real"] > share["standard"] + 0.1, share   # rest before and after counts
    a = signs.perform("Free", random.Random(3), {}, "standard")
    b = signs.perform("Free", random.Random(3), {})
    assert [a.at(t / 10.0) for t in range(50)] == [b.at(t / 10.0) for t in range(50)]


@pytest.mark.blender
def test_head_motion_scales_only_the_head(tmp_path):
    """--head-motion F: the head turns F / 0.3 times as far as the real look's default; the wrists, the
    framing and every other draw of the video stay the same; out-of-range scales are refused."""
    runs = {}
    for name, extra in (("default", []), ("full", ["--head-motion", "1"])):
        out = tmp_path / name
        r = render(out, "--subject", "s07", "--sign", "Why", "--seed", 101, "--frames", 3, "--width", 320,
                   "--height", 240, "--fps", 30, "--look", "real", "--quiet", *extra)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        stem = out / "s07_Why_101"
        runs[name] = json.loads(open(f"{stem}.json").read())["params"], labels(stem)
    (p0, rows0), (p1, rows1) = runs["default"], runs["full"]
    assert p0["head_motion_deg"] > 0
    assert abs(p1["head_motion_deg"] / p0["head_motion_deg"] - 1 / 0.3) < 0.05
    assert p0["camera"] == p1["camera"] and p0["head_scale"] == p1["head_scale"]
    for a, b in zip(rows0, rows1):
        for k in ("right_x", "right_y", "left_x", "left_y"):
            assert abs(float(a[k]) - float(b[k])) < 0.05, (k, a[k], b[k])
    bad = render(tmp_path / "bad", "--subject", "s07", "--sign", "Why", "--seed", 1, "--head-motion", "9")
    assert bad.returncode != 0 and "head-motion" in bad.stderr and "Traceback" not in bad.stderr
