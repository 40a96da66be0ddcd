"""Blender tier: scripts in tests/blender run under `blender -b --factory-startup` and fail the run."""
import csv
import os
import shutil
import subprocess
import sys

import pytest

from conftest import BUILD, PYTHON_DIR, ROOT, real_clip

SCRIPTS = ROOT / "tests" / "blender"
SHORT_CLIP = "asl_soup_320x240.mp4"      # 41 frames, 29.97 frames/s
SIGNER_CLIP = "sgbfss_signer_640x480.mp4"  # 133 frames, 640x480


def blender_cmd(script, *args, blend=None):
    if not shutil.which("blender"):
        pytest.fail("blender not installed (the README's test command installs it)")
    return ["blender", "-b", "--factory-startup", *([str(blend)] if blend else []), "--python-exit-code", "1",
            "-P", str(script), "--", *map(str, args)]


def run_blender(script, *args, blend=None, env=None):
    r = subprocess.run(blender_cmd(script, *args, blend=blend), capture_output=True, text=True, timeout=600, env=env)
    print(r.stdout[-3000:])
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "Traceback" not in r.stdout + r.stderr, r.stdout[-3000:] + r.stderr[-3000:]
    return r.stdout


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
    if not (ROOT / "avatar" / "build_avatar.py").exists():
        pytest.skip("avatar/build_avatar.py not written yet (headless.py builds our avatar)")
    good = real_clip(SHORT_CLIP)
    bad = tmp_path / "bad.mp4"
    bad.write_text("this is a text file, not a video\n")
    out = tmp_path / "out"
    # --out relative to the working folder, as a user types it
    r = subprocess.run(["blender", "-b", "--factory-startup", "-P", str(ROOT / "addon" / "headless.py"), "--",
                        "animate", str(good), str(bad), "--out", "out"], capture_output=True, text=True, timeout=600,
                       cwd=tmp_path)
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
