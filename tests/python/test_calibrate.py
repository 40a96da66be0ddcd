"""Calibration to one signer outside Blender: the add-on's next-frame rule, sasl.Model.calibrated,
`sasl train --base` and the simulated-user evaluation (tools/calibrate_eval.py)."""
import importlib.util
import subprocess
import sys

import numpy as np
import pytest

from conftest import REAL, ROOT, real_clip, run_sasl

DEMO = ROOT / "examples" / "demo_signer.mp4"
DEMO_LABELS = ROOT / "examples" / "demo_signer.csv"
MODEL = ROOT / "models" / "default.saslmodel"


def rule():
    spec = importlib.util.spec_from_file_location("calibrate", ROOT / "addon" / "core" / "calibrate.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.next_frame


def test_next_frame_takes_the_least_confident_first_then_spreads_over_the_range():
    next_frame = rule()
    conf = {f: 0.9 for f in range(100)}
    conf[50], conf[10] = 0.1, 0.2
    seq = []
    for _ in range(6):
        seq.append(next_frame(conf, seq))
    assert seq[:2] == [50, 10]
    assert seq[2] == 99  # the furthest from both among equally confident frames
    assert len(set(seq)) == 6 and min(abs(a - b) for i, a in enumerate(seq) for b in seq[:i]) >= 10
    assert next_frame(conf, [], first=60, last=80) in range(60, 81)
    assert next_frame({3: 0.5}, [3]) is None and next_frame({}, []) is None


@pytest.fixture(scope="module")
def demo_analysis(core):
    model = core.Model.load(str(MODEL))
    return model, core.analyse(str(DEMO), model, with_features=True)


@pytest.mark.slow
def test_calibrated_model_places_its_corrected_frames_and_saves_them(core, demo_analysis, tmp_path):
    model, r = demo_analysis
    frames = [f for f in range(0, int(r["frame_count"]), 15) if r["processed"][f]][:5]
    feats = np.stack([np.asarray(r["features"][f], np.float32).ravel() / 255.0 for f in frames])
    # cells the base model does not give there: the corrections must win on those very frames
    right = np.asarray([(int(r["right_cell"][f]) % 168) + 1 for f in frames], np.int32)
    left = np.asarray([0] + [(int(r["left_cell"][f]) + 13) % 168 + 1 for f in frames[1:]], np.int32)
    signer = core.Model.calibrated(str(MODEL), feats, right, left)
    assert signer.signer_exemplars == len(frames) and model.signer_exemplars == 0
    got = signer.predict(feats)
    assert list(got["right_cell"]) == list(right)
    assert list(got["left_cell"][1:]) == list(left[1:])
    assert np.allclose(got["right_prob"].sum(axis=1), 1.0)
    path = tmp_path / "signer.saslmodel"
    signer.save(str(path), True)
    back = core.Model.load(str(path))
    assert back.signer_exemplars == len(frames)
    assert list(back.predict(feats)["right_cell"]) == list(right)
    # The analysis consults the exemplars as predict does.
    again = core.analyse(str(DEMO), back)
    assert [int(again["right_cell"][f]) for f in frames] == list(right)


def test_calibrated_refuses_bad_input_with_one_clear_message(core):
    good = np.zeros((2, 1200), np.float32)
    cells = np.asarray([5, 6], np.int32)
    cases = [((np.zeros((2, 10), np.float32), cells, cells), "(n, 1200)"),
             ((good, np.asarray([5], np.int32), cells), "one cell per feature row"),
             ((good, np.asarray([5, 999], np.int32), cells), "outside 0..168"),
             ((good, np.asarray([0, 5], np.int32), np.asarray([0, 6], np.int32)), "gives neither wrist"),
             ((good[:0], cells[:0], cells[:0]), "no corrected frame")]
    for args, words in cases:
        with pytest.raises(core.Error, match=None) as e:
            core.Model.calibrated(str(MODEL), *args)
        assert words in str(e.value), str(e.value)
    with pytest.raises(core.Error, match="cannot open model file"):
        core.Model.calibrated(str(ROOT / "missing.saslmodel"), good, cells, cells)


@pytest.mark.slow
def test_cli_train_base_builds_a_signer_model_and_refuses_mismatches(core, tmp_path):
    out = tmp_path / "signer.saslmodel"
    r = run_sasl("train", "--base", MODEL, "--data", DEMO, DEMO_LABELS, "--out", out, "--compress")
    assert "calibrated on" in r.stdout and out.exists()
    m = core.Model.load(str(out))
    assert m.signer_exemplars > 10 and "calibrated" in m.info
    r = run_sasl("train", "--base", MODEL, "--data", DEMO, DEMO_LABELS, "--out", tmp_path / "x.saslmodel", "--C", "4",
                 check=False)
    assert r.returncode != 0 and "--C does not apply" in r.stderr and not (tmp_path / "x.saslmodel").exists()
    feat = tmp_path / "other.saslfeat"
    run_sasl("extract", DEMO, "--out", feat, "--set", "diff_span=3", "--quiet")
    r = run_sasl("train", "--base", MODEL, "--data", feat, DEMO_LABELS, "--out", tmp_path / "y.saslmodel", check=False)
    assert r.returncode != 0 and "other settings than the base model" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "y.saslmodel").exists()


@pytest.mark.slow
def test_simulated_user_table_on_a_real_clip(tmp_path):
    real_clip("asl_soup_320x240.mp4")
    r = subprocess.run([sys.executable, str(ROOT / "tools" / "calibrate_eval.py"), "--real", str(REAL), "--k", "2,4",
                        "--clips", "asl_soup_320x240", "--report", str(tmp_path)], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert "| asl_soup_320x240 | 41 | 24 |" in r.stdout and "K=4 within one %" in r.stdout
    assert (tmp_path / "report.md").exists() and (tmp_path / "report.json").exists()
    bad = subprocess.run([sys.executable, str(ROOT / "tools" / "calibrate_eval.py"), "--real", str(tmp_path / "none")],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and "not found" in bad.stderr and "Traceback" not in bad.stderr
