"""The temporal decoders of the core (native/src/decoder.cpp) through the module and the CLI: the
same cells as the Python reference of tools/evaluate.py, the SVMs' own cells kept beside the
decoder's, and bad settings refused with one line."""
import csv

import numpy as np
import pytest

from conftest import ROOT, make_clip, run_sasl

import evaluate  # noqa: E402  the reference implementations

DEMO = ROOT / "examples" / "demo_signer.mp4"
MODEL = ROOT / "models" / "default.saslmodel"


def settings(decoder, sigma=1.0, jump=0.01, window=5):
    return {"decoder": decoder, "prior_sigma": repr(sigma), "prior_jump": repr(jump), "smooth_window": str(window)}


def test_same_cells_as_the_reference_on_random_sequences(core):
    rng = np.random.default_rng(4)
    frames_total = 0
    for trial in range(30):
        T = int(rng.integers(1, 100))
        prob = rng.dirichlet(np.full(168, 0.05), size=T)  # peaked, as an SVM's probabilities are
        frames = np.cumsum(rng.integers(1, 4, size=T))  # gaps of unprocessed frames
        fps = float(rng.choice([15.0, 25.0, 30.0]))
        sigma, jump = float(rng.choice([0.5, 1.0, 2.5])), float(rng.choice([0.0, 0.01, 0.1]))
        ref = evaluate.viterbi(prob, frames, sigma=sigma, fps=fps, jump=jump)
        ours = core.decode(np.zeros(T, np.int32), prob, frames, fps, settings("viterbi", sigma, jump))
        np.testing.assert_array_equal(ours, ref, err_msg=f"viterbi, trial {trial}")
        ours = core.decode(np.zeros(T, np.int32), prob, frames, fps, settings("posterior", sigma, jump))
        np.testing.assert_array_equal(ours, evaluate.posterior(prob, frames, sigma=sigma, fps=fps, jump=jump),
                                      err_msg=f"posterior, trial {trial}")
        cells = rng.integers(1, 169, size=T).astype(np.int32)
        cells[rng.random(T) < 0.5] = 40  # holds for the majority filter to find
        for window in (3, 5, 9):
            np.testing.assert_array_equal(core.decode(cells, None, frames, fps, settings("smooth", window=window)),
                                          evaluate.smooth_holds(cells, frames, window), err_msg=f"smooth {window}")
        np.testing.assert_array_equal(core.decode(cells, None, frames, fps, settings("none")), cells)
        frames_total += T
    assert frames_total > 1000


def test_analyse_with_a_decoder(core):
    model = core.Model.load(str(MODEL))
    plain = core.analyse(str(DEMO), model)
    assert plain["decoder"] == "none"
    np.testing.assert_array_equal(plain["svm_right_cell"], plain["right_cell"])
    processed = np.flatnonzero(plain["processed"])
    assert len(processed) > 20
    for name in ("viterbi", "posterior", "smooth"):
        r = core.analyse(str(DEMO), model, decoder={"decoder": name})
        assert r["decoder"] == name
        changed = 0
        for wrist in ("right", "left"):
            # The SVMs' own cells are kept, the decoder's are those of decode() over them.
            np.testing.assert_array_equal(r["svm_" + wrist + "_cell"], plain[wrist + "_cell"])
            expected = core.decode(plain[wrist + "_cell"][processed], plain[wrist + "_prob"][processed], processed,
                                   plain["fps"], {"decoder": name}, model)
            np.testing.assert_array_equal(r[wrist + "_cell"][processed], expected)
            changed += int((r[wrist + "_cell"] != plain[wrist + "_cell"]).sum())
        assert changed > 0, name  # the demo clip has frames a decoder changes
    with pytest.raises(core.Error, match="unknown decoder 'kalman'"):
        core.analyse(str(DEMO), model, decoder={"decoder": "kalman"})
    with pytest.raises(core.Error, match="prior_jump"):
        core.analyse(str(DEMO), model, decoder={"decoder": "viterbi", "prior_jump": "1.5"})
    names = [p["name"] for p in core.decoder_param_table()]
    assert names == ["decoder", "prior_sigma", "prior_jump", "smooth_window"]
    assert core.decoder_defaults()["decoder"] == "none"


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_predict_with_a_decoder(core, tmp_path):
    none_csv, vit_csv = tmp_path / "none.csv", tmp_path / "viterbi.csv"
    run_sasl("predict", DEMO, "--model", MODEL, "--out", none_csv, "--quiet")
    run_sasl("predict", DEMO, "--model", MODEL, "--out", vit_csv, "--decoder", "viterbi", "--decoder-set",
             "prior_sigma=1.5", "--quiet")
    plain, vit = read_csv(none_csv), read_csv(vit_csv)
    assert "svm_right_cell" not in plain[0]
    assert len(plain) == len(vit)
    model = core.Model.load(str(MODEL))
    r = core.analyse(str(DEMO), model, decoder={"decoder": "viterbi", "prior_sigma": "1.5"})
    for i, (p, v) in enumerate(zip(plain, vit)):
        assert v["svm_right_cell"] == p["right_cell"] and v["svm_left_cell"] == p["left_cell"], i
        if v["processed"] == "1":
            assert int(v["right_cell"]) == r["right_cell"][i] and int(v["left_cell"]) == r["left_cell"][i], i


def test_bad_decoder_settings_are_refused(sasl_bin, tmp_path):
    out = tmp_path / "p.csv"
    for args, rc, message in [(["--decoder", "kalman"], 1, "unknown decoder 'kalman'"),
                              (["--decoder-set", "prior_sigma"], 2, "--decoder-set needs NAME=VALUE"),
                              (["--decoder-set", "window=5"], 1, "unknown decoder parameter 'window'"),
                              (["--decoder-set", "smooth_window=2"], 1, "smooth_window: 2 is outside 3..99")]:
        r = run_sasl("predict", DEMO, "--model", MODEL, "--out", out, *args, check=False)
        assert r.returncode == rc, (args, r.stderr)
        assert message in r.stderr and r.stderr.count("\n") == 1, r.stderr
        assert not out.exists()


def test_viterbi_needs_a_model_with_probabilities(sasl_bin, tmp_path):
    video, _ = make_clip(tmp_path, "small", seed=5, frames=40, width=320, height=240)
    labels = tmp_path / "cells.csv"
    labels.write_text("frame,right_cell,left_cell\n" + "".join(f"{i},{1 + i % 7},{20 + i % 5}\n" for i in range(40)))
    small = tmp_path / "small.saslmodel"
    run_sasl("train", "--data", video, labels, "--out", small, "--no-probability", "--quiet")
    out = tmp_path / "p.csv"
    r = run_sasl("predict", video, "--model", small, "--out", out, "--decoder", "viterbi", check=False)
    assert r.returncode == 1 and "trained without" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not out.exists()
    run_sasl("predict", video, "--model", small, "--out", out, "--decoder", "smooth", "--quiet")
    assert "svm_right_cell" in read_csv(out)[0]


def test_batch_decodes_as_predict_does(sasl_bin, tmp_path):
    single = tmp_path / "single.csv"
    run_sasl("predict", DEMO, "--model", MODEL, "--out", single, "--decoder", "posterior", "--quiet")
    run_sasl("batch", DEMO, "--model", MODEL, "--out-dir", tmp_path / "batch", "--decoder", "posterior", "--quiet")
    assert (tmp_path / "batch" / "demo_signer.csv").read_text() == single.read_text()
