"""The Python module (what Blender's Python uses): NumPy results, progress, cancellation, errors."""
import numpy as np
import pytest

from conftest import ROOT, real_clip

MODEL = ROOT / "models" / "default.saslmodel"


def test_capabilities(core):
    assert "cpu" in core.available_backends()
    assert isinstance(core.has_cuda(), bool)
    assert isinstance(core.cuda_devices(), list)
    assert set(core.presets()) == {"default", "mod", "orig"}
    names = {p["name"] for p in core.param_table()}
    assert {"hue_bin_width", "erode_size", "min_motion_pixels", "motion"} <= names
    assert core.preset_params("mod")["hue_bin_width"] == "8"
    assert core.preset_params("orig")["motion"] == "mog2"


def test_analyse_returns_numpy_arrays_with_progress(core):
    model = core.Model.load(str(MODEL))
    calls = []
    r = core.analyse(str(real_clip("asl_soup_320x240.mp4")), model, progress=lambda d, t: calls.append((d, t)))
    n = r["frame_count"]
    assert n == 41 and r["width"] == 320 and r["height"] == 240
    assert r["faces"].shape == (n, 4) and r["processed"].dtype == np.bool_
    assert r["right_prob"].shape == (n, model.cell_count)
    processed = r["processed"]
    assert processed.sum() > 0
    assert np.all((r["right_cell"][processed] >= 1) & (r["right_cell"][processed] <= 168))
    assert np.all(r["right_cell"][~processed] == 0)
    assert np.allclose(r["right_prob"][processed].sum(axis=1), 1, atol=1e-3)
    assert calls[-1][0] == n and len(calls) == n
    # Nothing had to change to carry on (warnings name what a backend changed, e.g. out of device memory).
    assert r["warnings"] == []
    assert r["frames_with_held_face"] == int(r["face_held"].sum())


def test_model_predict_on_features_gives_the_analysis_cells(core):
    """Model.predict on the features analyse returns: the same cells and probabilities as the analysis
    (the same classifier); bad shapes are sasl errors."""
    model = core.Model.load(str(MODEL))
    r = core.analyse(str(real_clip("asl_soup_320x240.mp4")), model, with_features=True)
    rows = [i for i, p in enumerate(r["processed"]) if p]
    features = np.array([r["features"][i].reshape(-1) / 255.0 for i in rows], np.float32)
    out = model.predict(features)
    assert np.array_equal(out["right_cell"], r["right_cell"][rows])
    assert np.array_equal(out["left_cell"], r["left_cell"][rows])
    assert np.allclose(out["right_prob"], r["right_prob"][rows], atol=1e-6)
    cells_only = model.predict(features, probability=False)
    assert set(cells_only) == {"right_cell", "left_cell"} and len(cells_only["right_cell"]) == len(rows)
    with pytest.raises(core.Error, match="features must be"):
        model.predict(np.zeros((2, 7), np.float32))


def test_cancel_from_progress_callback(core):
    seen = []

    def progress(done, total):
        seen.append(done)
        return done < 5

    with pytest.raises(core.Cancelled):
        core.analyse(str(real_clip("asl_soup_320x240.mp4")), progress=progress)
    assert seen[-1] == 5


def test_errors_are_sasl_errors(core):
    with pytest.raises(core.Error, match="file not found"):
        core.analyse("/nonexistent.mp4")
    with pytest.raises(core.Error, match="unknown parameter"):
        core.analyse(str(real_clip("asl_soup_320x240.mp4")), params={"no_such": "1"})
    with pytest.raises(core.Error):
        core.Model.load("/nonexistent.saslmodel")


def test_stage_images(core):
    st = core.stage_images(str(real_clip("sgbfss_signer_640x480.mp4")), 60)
    assert st["face"].shape == (480, 640, 3)
    for k in ("skin", "motion", "moving_skin", "cleaned"):
        assert st[k].shape == (480, 640)
    assert st["features"].shape == (30, 40)
    assert st["face_found"] and st["cleaned"].any()


def test_grid_helpers_match_design(core):
    face = (270.0, 140.0, 100.0, 100.0)  # s = 50, centre (320, 190), origin (-30, 40)
    assert core.pixel_to_cell(-30, 40, face) == 1
    assert core.pixel_to_cell(10_000, 10_000, face) == 168
    for cell in range(1, 169):
        x, y = core.cell_centre(cell, face)
        assert core.pixel_to_cell(x, y, face) == cell


def test_analyse_from_threads_at_once(clips):
    """Two threads whose first module call makes arrays at the same time (a fresh interpreter): this
    deadlocked while pybind11's numpy lookup was first made there rather than at import."""
    import subprocess
    import sys

    from conftest import PYTHON_DIR
    video, _ = clips["test"]
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]); import sasl\n"
        "from concurrent.futures import ThreadPoolExecutor\n"
        "m = sasl.Model.load(sys.argv[2])\n"
        "with ThreadPoolExecutor(2) as pool:\n"
        "    results = list(pool.map(lambda p: sasl.analyse(sys.argv[3], m, params=p), [{}, {'plain': 'true'}]))\n"
        "print('frames', [len(r['processed']) for r in results])\n")
    r = subprocess.run([sys.executable, "-c", script, str(PYTHON_DIR), str(MODEL), str(video)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "frames [120, 120]" in r.stdout
