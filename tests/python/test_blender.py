"""Blender tier: scripts in tests/blender run under `blender -b --factory-startup` and fail the run."""
import csv
import os
import shutil
import subprocess
import sys

import pytest

from conftest import BUILD, PYTHON_DIR, ROOT, real_clip, run_sasl

SCRIPTS = ROOT / "tests" / "blender"
SHORT_CLIP = "asl_soup_320x240.mp4"      # 41 frames, 29.97 frames/s
SIGNER_CLIP = "sgbfss_signer_640x480.mp4"  # 133 frames, 640x480


def blender_cmd(script, *args, blend=None):
    if not shutil.which("blender"):
        pytest.fail("blender not installed (the README's test command installs it)")
    return ["blender", "-b", "--factory-startup", *([str(blend)] if blend else []), "--python-exit-code", "1",
            "-P", str(script), "--", *map(str, args)]


def module_env(**extra):
    """The environment for a Blender run: the add-on takes the module of the build under test
    ($SASL_BUILD_DIR/python); without SASL_NATIVE_PATH it would fall back to the source tree's build/."""
    return {**os.environ, "SASL_NATIVE_PATH": str(PYTHON_DIR), **extra}


def run_blender(script, *args, blend=None, env=None):
    env = module_env() if env is None else env
    r = subprocess.run(blender_cmd(script, *args, blend=blend), capture_output=True, text=True, timeout=600, env=env)
    print(r.stdout[-3000:])
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "Traceback" not in r.stdout + r.stderr, r.stdout[-3000:] + r.stderr[-3000:]
    return r.stdout


def run_in_xvfb(script, args, out, tools=("Xvfb", "xdotool")):
    """A window test: `script` under Blender with its window on a virtual display (Xvfb), at the
    default layout (1920x1080); returns (the JSON report it wrote to `out`, the finished process)."""
    import json
    import random
    import time
    for tool in tools:
        if not shutil.which(tool):
            pytest.skip(f"{tool} not installed (the README's test command installs it)")
    display = f":{random.randint(200, 900)}"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "1920x1080x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(2)
        r = subprocess.run(["blender", "--factory-startup", "-P", str(SCRIPTS / script), "--", *map(str, args), str(out)],
                           capture_output=True, text=True, timeout=600, env=module_env(DISPLAY=display))
    finally:
        xvfb.terminate()
        xvfb.wait(10)
    assert out.exists(), r.stdout[-3000:] + r.stderr[-3000:]
    report = json.loads(out.read_text())
    print(json.dumps(report, indent=1)[:6000])
    assert not report["errors"], report["errors"]
    return report, r


def test_module_imports_and_analyses_in_blender():
    out = run_blender(ROOT / "tests" / "blender" / "test_module_in_blender.py", PYTHON_DIR,
                      real_clip("asl_soup_320x240.mp4"))
    assert "BLENDER" in out


def test_register_unregister_leaves_no_trace():
    assert "REGISTER OK" in run_blender(SCRIPTS / "test_register.py")


def test_preview_makes_six_stage_images_that_follow_the_parameters():
    assert "PREVIEW OK" in run_blender(SCRIPTS / "test_preview.py", real_clip(SIGNER_CLIP), 60)


def test_animate_keys_every_processed_frame_at_the_mapped_cells():
    assert "ANIMATE OK" in run_blender(SCRIPTS / "test_animate.py", real_clip(SHORT_CLIP))


def test_cancel_leaves_the_scene_untouched():
    out = run_blender(SCRIPTS / "test_cancel.py", real_clip(SHORT_CLIP))
    assert "CANCEL OK" in out and out.count("cancelled: the scene is unchanged") == 3


def test_errors_are_reports_not_tracebacks(tmp_path):
    out = run_blender(SCRIPTS / "test_errors.py", real_clip(SHORT_CLIP), tmp_path)
    assert "ERRORS OK" in out


def processed_frames(csv_path):
    rows = list(csv.DictReader(open(csv_path)))
    return rows, sum(1 for r in rows if r["processed"] in ("1", "true", "True"))


def test_headless_batch_goes_on_past_a_broken_video(tmp_path):
    good = real_clip(SHORT_CLIP)
    bad = tmp_path / "bad.mp4"
    bad.write_text("this is a text file, not a video\n")
    out = tmp_path / "out"
    # --out relative to the working folder, as a user types it
    r = subprocess.run(["blender", "-b", "--factory-startup", "-P", str(ROOT / "addon" / "headless.py"), "--",
                        "animate", str(good), str(bad), "--out", "out"], capture_output=True, text=True, timeout=600,
                       cwd=tmp_path, env=module_env())
    log = r.stdout + r.stderr
    print(log[-3000:])
    assert r.returncode != 0, "a failed video must fail the batch\n" + log[-3000:]
    assert "Traceback" not in log
    lines = r.stdout.splitlines()
    good_lines = [ln for ln in lines if ln.startswith(good.stem + ":") and "processed" in ln]
    bad_lines = [ln for ln in lines if ln.startswith("bad.mp4: FAILED")]
    assert len(good_lines) == 1 and len(bad_lines) == 1, log[-3000:]
    assert "headless: 1 of 2 videos animated" in r.stdout
    blend, csv_path = out / (good.stem + ".blend"), out / (good.stem + ".csv")
    assert blend.is_file() and csv_path.is_file()
    assert sorted(p.name for p in out.iterdir()) == sorted([blend.name, csv_path.name]), "stray outputs"
    rows, processed = processed_frames(csv_path)
    assert len(rows) == 41 and processed > 0
    assert f"{processed} processed" in good_lines[0]
    check = run_blender(SCRIPTS / "check_blend_keys.py", csv_path, blend=blend)
    assert f"KEYS {processed} {processed} PROCESSED {processed}" in check


@pytest.fixture(scope="module")
def addon_zip(tmp_path_factory):
    z = tmp_path_factory.mktemp("zip") / "sasl_avatar-test.zip"
    r = subprocess.run([sys.executable, str(ROOT / "build_addon.py"), "--no-build", "--build-dir", str(BUILD),
                        "--out", str(z)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return z


def test_zip_installs_into_a_clean_blender_and_animates(addon_zip, tmp_path):
    user = tmp_path / "user"
    env = {k: v for k, v in os.environ.items() if k != "SASL_NATIVE_PATH"}
    env.update(BLENDER_USER_CONFIG=str(user / "config"), BLENDER_USER_SCRIPTS=str(user / "scripts"),
               BLENDER_USER_DATAFILES=str(user / "datafiles"))
    out = run_blender(SCRIPTS / "test_zip_install.py", addon_zip, real_clip(SHORT_CLIP), env=env)
    assert "ZIP OK" in out
    assert (user / "scripts" / "addons" / "sasl_avatar" / "native" / "sasl").is_dir()


def test_avatar_rig_reaches_targets_naturally():
    out = run_blender(ROOT / "tests" / "blender" / "test_avatar.py", ROOT)
    assert "AVATAR OK" in out


def test_reliability_cases_in_blender(tmp_path):
    """The add-on's reliability cases in one Blender run: no target rig, targets deleted mid-run,
    cancelling half way, '//' paths in an unsaved file, re-runs, undo, CUDA chosen without a CUDA device, the running flag."""
    out = run_blender(SCRIPTS / "test_reliability.py", "scene", real_clip(SHORT_CLIP), tmp_path)
    assert "RELIABILITY OK" in out
    if "SASL-CUDA-FALLBACK-RUN-DONE" in out:  # the operator's own report, as Blender printed it
        before = out[:out.index("SASL-CUDA-FALLBACK-RUN-DONE")].splitlines()
        warnings = [ln for ln in before if ln.startswith("Warning: ") and "using CPU" in ln]
        assert warnings and "not available here" in warnings[-1], before[-10:]


def headless(*args, env=None, cwd=None):
    blender = shutil.which("blender") or pytest.fail("blender not installed (the README's test command installs it)")
    r = subprocess.run([blender, "-b", "--factory-startup", "-P", str(ROOT / "addon" / "headless.py"), "--", *map(str, args)],
                       capture_output=True, text=True, timeout=600, env=env or module_env(), cwd=cwd)
    log = r.stdout + r.stderr
    print(log[-3000:])
    assert "Traceback" not in log, log[-3000:]
    return r, log


def file_identity(path):
    import hashlib
    st = path.stat()
    return st.st_ino, st.st_mtime_ns, hashlib.sha256(path.read_bytes()).hexdigest()


def test_headless_outputs_survive_failed_runs_and_play_without_python(tmp_path, core):
    """headless.py: --backend cuda without a device falls back to the CPU with a line; the .blend it
    writes plays with auto-run off (no Python drivers or text blocks); a later run of the same video
    that fails after the analysis (ffmpeg fails in --render) or in it (a broken file) leaves the earlier
    .blend and .csv untouched, with no part files left; a bad --out or a missing ffmpeg is one line."""
    ffmpeg = shutil.which("ffmpeg")
    if not ffmpeg:
        pytest.fail("ffmpeg not installed (the README's test command installs it)")
    good = real_clip(SHORT_CLIP)
    out = tmp_path / "out"
    r, log = headless("animate", good, "--out", out, "--backend", "cuda")
    assert r.returncode == 0, log[-3000:]
    if not core.has_cuda():
        assert any(ln.startswith(f"{good.stem}: backend cuda is not available here (") and ln.endswith("): using CPU")
                   for ln in r.stdout.splitlines()), log[-3000:]
    blend, csv_path = out / (good.stem + ".blend"), out / (good.stem + ".csv")
    assert sorted(p.name for p in out.iterdir()) == sorted([blend.name, csv_path.name])
    assert "PLAYBACK OK" in run_blender(SCRIPTS / "test_reliability.py", "playback", csv_path, blend=blend)
    earlier = {p.name: file_identity(p) for p in (blend, csv_path)}

    def unchanged(label):
        now = {p.name: file_identity(p) for p in out.iterdir()}
        assert now == earlier, f"{label}: the earlier outputs changed or part files were left: {sorted(now)}"

    # The same video's name, 6 frames, rendered: the analysis and the .blend succeed, ffmpeg fails.
    same = tmp_path / "again" / good.name
    same.parent.mkdir()
    subprocess.run([ffmpeg, "-v", "error", "-i", str(good), "-frames:v", "6", "-pix_fmt", "yuv420p", str(same)],
                   check=True, timeout=120)
    fake = tmp_path / "fakebin"
    fake.mkdir()
    (fake / "ffmpeg").write_text("#!/bin/sh\necho 'fake ffmpeg: simulated failure' >&2\nexit 1\n")
    (fake / "ffmpeg").chmod(0o755)
    r, log = headless("animate", same, "--out", out, "--render", "--verbose",  # --verbose: Blender's "Saved" lines
                      env=module_env(PATH=f"{fake}:{os.environ.get('PATH', '/usr/bin:/bin')}"))
    assert r.returncode == 1, log[-3000:]
    assert f"{good.name}: FAILED: ffmpeg failed: fake ffmpeg: simulated failure" in r.stdout.splitlines(), log[-3000:]
    assert "part-" in log and "Saved" in log, "the run should have failed after writing its .blend part"
    unchanged("ffmpeg failed after the .blend was written")

    broken = tmp_path / "broken" / good.name
    broken.parent.mkdir()
    broken.write_bytes(good.read_bytes()[:2000])  # the start of the same video, cut off
    r, log = headless("animate", broken, "--out", out)
    assert r.returncode == 1 and any(ln.startswith(f"{good.name}: FAILED: ") for ln in r.stdout.splitlines()), log[-3000:]
    unchanged("a broken video of the same name")

    r, log = headless("animate", good, "--out", blend)  # --out names a file
    assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].startswith("headless: cannot use --out "), log[-3000:]
    empty = tmp_path / "empty_path"
    empty.mkdir()
    r, log = headless("animate", good, "--out", out, "--render", env=module_env(PATH=str(empty)))
    assert r.returncode == 1 and "headless: --render needs ffmpeg (apt-get install ffmpeg)" in r.stderr, log[-3000:]
    unchanged("bad --out, no ffmpeg")


def test_headless_progress_lines_and_no_render_chatter(tmp_path):
    """A progress line per stage with percent, frames/s and time left (a line every few seconds when
    the output is not a terminal, the last one always), Blender's per-frame render lines and the
    hidden part file's name kept out, the summary line at the end."""
    if not shutil.which("ffmpeg"):
        pytest.skip("ffmpeg not installed")
    demo = ROOT / "examples" / "demo_signer.mp4"
    r = subprocess.run(blender_cmd(ROOT / "addon" / "headless.py", "animate", demo, "--out", tmp_path, "--render"),
                       capture_output=True, text=True, timeout=900, env=module_env())
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    lines = r.stdout.splitlines()
    assert any(ln.startswith("  demo_signer: analysing 100% (90/90 frames") for ln in lines), r.stdout[-2000:]
    assert any(ln.startswith("  demo_signer: rendering 100% (90/90 frames") for ln in lines), r.stdout[-2000:]
    assert any("frames/s" in ln and "s left" in ln for ln in lines if "rendering" in ln), r.stdout[-2000:]
    assert not any(ln.startswith(("Saved:", "Info: Saved", " Time:")) for ln in lines), r.stdout[-2000:]
    assert "part-" not in r.stdout + r.stderr
    assert lines[-2].startswith("demo_signer: 90 frames, 90 processed") and lines[-1] == "headless: 1 of 1 videos animated"


def test_headless_with_a_decoder(tmp_path):
    """headless.py --decoder viterbi: the CSV has the decoder's cells and the SVMs' own beside them, the
    same as `sasl predict --decoder viterbi`; one key per processed frame; bad decoder settings are one
    line and exit code 1 before any video."""
    good = real_clip(SHORT_CLIP)
    out = tmp_path / "out"
    r, log = headless("animate", good, "--out", out, "--decoder", "viterbi", "--decoder-set", "prior_sigma=1.5")
    assert r.returncode == 0, log[-3000:]
    csv_path = out / (good.stem + ".csv")
    predicted = tmp_path / "predict.csv"
    run_sasl("predict", good, "--model", ROOT / "models" / "default.saslmodel", "--out", predicted, "--decoder", "viterbi",
             "--decoder-set", "prior_sigma=1.5", "--quiet")
    assert csv_path.read_text() == predicted.read_text()
    header = csv_path.read_text().splitlines()[0].split(",")
    assert header[-2:] == ["svm_right_cell", "svm_left_cell"]
    processed = sum(1 for row in csv_path.read_text().splitlines()[1:] if row.split(",")[6] == "1")
    check = run_blender(SCRIPTS / "check_blend_keys.py", csv_path, blend=out / (good.stem + ".blend"))
    assert f"KEYS {processed} {processed} PROCESSED {processed}" in check, check[-3000:]
    for args, message in [(["--decoder-set", "prior_jump=3"], "prior_jump: 3 is outside 0..0.999"),
                          (["--decoder-set", "sigma=1"], "unknown decoder parameter 'sigma'"),
                          (["--decoder-set", "prior_sigma"], "--decoder-set needs NAME=VALUE")]:
        r, log = headless("animate", good, "--out", tmp_path / "bad", *args)
        assert r.returncode == 1 and r.stderr.strip().splitlines()[-1].startswith("headless: ") and message in r.stderr, \
            log[-3000:]
        assert not (tmp_path / "bad" / (good.stem + ".csv")).exists()


def test_calibrate_to_one_signer_end_to_end(tmp_path):
    """Analyse, next frame to correct, targets onto the labelled hands, accept, undo, save and reopen,
    train the signer model, keys on its cells (tests/blender/test_calibrate.py)."""
    demo = ROOT / "examples" / "demo_signer.mp4"
    out = run_blender(SCRIPTS / "test_calibrate.py", demo, demo.with_suffix(".csv"), tmp_path)
    assert "CALIBRATE OK" in out


def test_window_esc_ends_the_run_at_once_and_the_camera_view_shows_the_video(tmp_path):
    """In a real Blender window under Xvfb: Esc at three moments of a run (while the model loads,
    early, later) ends the operator in the Esc event itself with the scene unchanged; after a full
    run the camera view shows the video behind the avatar (its pixels follow the video frame)."""
    if not shutil.which("ffmpeg"):
        pytest.skip("ffmpeg not installed (the README's test command installs it)")
    demo = ROOT / "examples" / "demo_signer.mp4"
    long_clip = tmp_path / "demo_x20.mp4"  # 1,800 frames: long enough to catch the run going
    subprocess.run(["ffmpeg", "-v", "error", "-y", "-stream_loop", "19", "-i", str(demo), "-c", "copy",
                    str(long_clip)], check=True, timeout=120)
    report, _ = run_in_xvfb("window_cancel.py", [long_clip], tmp_path / "window.json")
    assert len(report["trials"]) == 3
    for t in report["trials"]:
        where = f"Esc {t['delay_s']} s after the click"
        assert t["invoke"] == ["RUNNING_MODAL"], where
        assert t["esc_seen"], f"{where}: the operator never saw the Esc"
        assert t["esc_returned"] == ["CANCELLED"] and t["running_after_esc"] is False, where
        assert t["ended"] and not t["changed"], f"{where}: the scene changed: {t['changed']}"
    view = report["camera_view"]
    assert view["mean_abs_difference"] > 0.02, f"the video adds nothing to the camera view: {view}"
    assert view["corr_added_video"] > 0.5, f"what the camera view adds does not follow the video frame: {view}"


def test_window_go_live_records_the_offline_keys_and_survives_quit(tmp_path):
    """Go live in a real Blender window under Xvfb on a real clip played as a live source: with every
    frame analysed the recorded keys are the offline analysis's (lead-in off) on 100 % of the frames;
    at the clip's own rate the take analyses frames and moves the targets; a take still running when
    Blender quits ends cleanly (no crash, no hang, exit code 0)."""
    report, r = run_in_xvfb("window_live.py", [real_clip(SIGNER_CLIP)], tmp_path / "live.json", tools=("Xvfb",))
    every, own_rate = report["takes"]
    assert every["stats"]["dropped"] == 0 and every["stats"]["ended"] and every["rows"] == 133
    c = every["compare"]
    assert c["keys_right"] == c["keys_left"] == c["offline_processed"] > 100
    assert c["equal"] == c["keyed_checked"] == 2 * c["offline_processed"], c
    assert own_rate["stats"]["ended"] and own_rate["stats"]["analysed"] > 0 and own_rate["latencies_ms"]
    assert own_rate["stats"]["captured"] == 133
    # 3: quit with a take running.
    assert report["quit_take_invoke"] == ["RUNNING_MODAL"]
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "sasl: live take:" in r.stdout.split("window_live: quitting with a take running")[-1]
    assert "Traceback" not in r.stdout + r.stderr


def test_window_preview_thumbnail_follows_the_previewed_frame(tmp_path):
    """In a real Blender window under Xvfb (previews are drawn only there): the Preview panel's
    thumbnail after previewing frame 10, then frame 70, is each time the stage image of that frame,
    not the first one shown."""
    report, _ = run_in_xvfb("window_preview.py", [real_clip(SIGNER_CLIP)], tmp_path / "preview.json")
    assert [f["frame"] for f in report["frames"]] == [10, 70]
    apart = report["thumbnails_differ_by"]
    assert apart > 0.03, "the thumbnail did not change with the frame"
    for f in report["frames"]:
        # Each thumbnail is its own frame's image (up to the preview's filtering), much nearer to it
        # than the two frames' thumbnails are to each other.
        assert f["thumbnail_vs_image"] < 0.7 * apart, f
