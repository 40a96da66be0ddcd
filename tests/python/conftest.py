"""Shared fixtures: where the build, the CLI, the module, the real clips and generated clips are;
the `blender` marker on every test of test_blender.py (markers: pytest.ini)."""
import gzip
import os
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
BUILD = pathlib.Path(os.environ.get("SASL_BUILD_DIR", ROOT / "build"))
# The project's shared folder; its real/ holds the real signer clips (and real/labels/ their labels).
# $SASL_SHARED_DIR, default ../shared beside the checkout. The C++ tests read the same variable
# (tests/cpp/test_paths.hpp).
SHARED = pathlib.Path(os.environ.get("SASL_SHARED_DIR") or ROOT.parent / "shared")
REAL = SHARED / "real"
SASL = BUILD / "bin" / "sasl"
PYTHON_DIR = BUILD / "python"
GENERATOR = ROOT / "tools" / "make_procedural_clip.py"

# The native module (build/python) and the tools (tools/: sasltools and the scripts the tests import).
sys.path[:0] = [str(PYTHON_DIR), str(ROOT / "tools")]


def model_text(path):
    """A model file's text: the shipped model is gzip-compressed (sasl train --compress)."""
    data = pathlib.Path(path).read_bytes()
    return gzip.decompress(data) if data[:2] == b"\x1f\x8b" else data


def real_missing(*names):
    """Why a test that needs these files of the real-clip folder skips."""
    return f"{', '.join(names)} not found in {REAL} (the real clips: $SASL_SHARED_DIR/real, default ../shared/real)"


def real_clip(name):
    """A file of the real-clip folder; the calling test skips, saying where it looked, when it is missing."""
    path = REAL / name
    if not path.exists():
        pytest.skip(real_missing(name))
    return path


def pytest_collection_modifyitems(config, items):
    # The Blender tier: test_blender.py runs the scripts of tests/blender under `blender -b`.
    for item in items:
        if item.path.name == "test_blender.py":
            item.add_marker(pytest.mark.blender)


@pytest.fixture(scope="session")
def sasl_bin():
    if not SASL.exists():
        pytest.fail(f"{SASL} not built")
    return SASL


@pytest.fixture(scope="session")
def core():
    import sasl  # noqa: the module built into build/python
    return sasl


def run_sasl(*args, check=True):
    r = subprocess.run([str(SASL), *map(str, args)], capture_output=True, text=True, timeout=600)
    if check and r.returncode != 0:
        raise AssertionError(f"sasl {' '.join(map(str, args))} failed ({r.returncode}): {r.stderr}")
    return r


def make_clip(directory, name, seed, frames=90, width=640, height=480, fps=15, extra=()):
    video = directory / f"{name}.mp4"
    labels = directory / f"{name}.csv"
    if not video.exists():
        subprocess.run([sys.executable, str(GENERATOR), "--out", str(video), "--labels", str(labels), "--seed", str(seed),
                        "--frames", str(frames), "--width", str(width), "--height", str(height), "--fps", str(fps), *extra],
                       check=True, capture_output=True, timeout=600)
    return video, labels


@pytest.fixture(scope="session")
def clips(tmp_path_factory):
    """Two procedural clips with different motion: one to train on, one to test on."""
    d = tmp_path_factory.mktemp("clips")
    return {"train": make_clip(d, "train", seed=12, frames=600), "test": make_clip(d, "test", seed=23, frames=120)}
