"""Blender tier: scripts in tests/blender run under `blender -b --factory-startup` and fail the run."""
import shutil
import subprocess

import pytest

from conftest import PYTHON_DIR, ROOT, real_clip


def run_blender(script, *args):
    if not shutil.which("blender"):
        pytest.fail("blender not installed (the README's test command installs it)")
    r = subprocess.run(["blender", "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(script), "--", *map(str, args)],
                       capture_output=True, text=True, timeout=600)
    print(r.stdout[-3000:])
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r.stdout


def test_module_imports_and_analyses_in_blender():
    out = run_blender(ROOT / "tests" / "blender" / "test_module_in_blender.py", PYTHON_DIR,
                      real_clip("asl_soup_320x240.mp4"))
    assert "BLENDER" in out
