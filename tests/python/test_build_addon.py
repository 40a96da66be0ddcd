"""build_addon.py: the zip's layout, and clear refusals when the module or the model is missing."""
import ast
import subprocess
import sys
import sysconfig
import zipfile

import pytest

from conftest import BUILD, ROOT

sys.path.insert(0, str(ROOT))
import build_addon  # noqa: E402

SCRIPT = ROOT / "build_addon.py"


def run(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True, text=True, timeout=600)


def bl_version():
    tree = ast.parse((ROOT / "addon" / "__init__.py").read_text())
    info = next(n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "bl_info")
    return ".".join(map(str, ast.literal_eval(info)["version"]))


def test_help_says_which_targets_the_zip_fits():
    r = run("--help")
    assert r.returncode == 0 and "Debian" in r.stdout and "--no-build" in r.stdout and "--python" in r.stdout


def test_zip_layout(tmp_path):
    out = tmp_path / "a.zip"
    r = run("--no-build", "--build-dir", BUILD, "--out", out)
    assert r.returncode == 0, r.stderr
    assert str(out) in r.stdout and "bytes" in r.stdout
    names = set(zipfile.ZipFile(out).namelist())
    assert all(n.startswith("sasl_avatar/") for n in names)
    want = {"sasl_avatar/" + p.relative_to(ROOT / "addon").as_posix()
            for p in list((ROOT / "addon").glob("*.py")) + list((ROOT / "addon" / "core").glob("*.py"))}
    want |= {"sasl_avatar/blender_manifest.toml", "sasl_avatar/native/sasl/__init__.py",
             "sasl_avatar/native/sasl/_core" + sysconfig.get_config_var("EXT_SUFFIX"),
             "sasl_avatar/data/default.saslmodel", "sasl_avatar/data/haarcascade_frontalface_alt2.xml",
             "sasl_avatar/avatar_builder.py"}
    assert names == want, (sorted(names - want), sorted(want - names))
    z = zipfile.ZipFile(out)
    assert z.read("sasl_avatar/avatar_builder.py") == (ROOT / "avatar" / "build_avatar.py").read_bytes()
    assert z.read("sasl_avatar/data/default.saslmodel") == (ROOT / "models" / "default.saslmodel").read_bytes()
    assert not [p for p in tmp_path.iterdir() if p.name != "a.zip"], "temporary file left behind"


def test_default_name_carries_the_bl_info_version():
    assert build_addon.addon_version() == bl_version()


def test_one_version_everywhere():
    """CMake's project version is the version: bl_info, the manifest and the built module agree."""
    version = build_addon.project_version()
    assert build_addon.checked_version() == version
    assert bl_version() == version and build_addon.manifest_version() == version
    header = (BUILD / "generated" / "include" / "sasl" / "version.hpp").read_text()
    assert f'#define SASL_VERSION "{version}"' in header


def test_missing_module_is_refused(tmp_path):
    out = tmp_path / "b.zip"
    r = run("--no-build", "--build-dir", tmp_path / "no_build_here", "--out", out)
    assert r.returncode == 1 and "native module" in r.stderr and "missing" in r.stderr
    assert "Traceback" not in r.stderr and not list(tmp_path.iterdir())


@pytest.mark.parametrize("what", ["MODEL", "AVATAR", "CASCADE"])
def test_missing_model_avatar_or_cascade_is_refused(tmp_path, monkeypatch, capsys, what):
    monkeypatch.setattr(build_addon, what, str(tmp_path / "none.file"))
    out = tmp_path / "c.zip"
    assert build_addon.main(["--no-build", "--build-dir", str(BUILD), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "none.file is missing" in err and not out.exists()


@pytest.mark.parametrize("python", ["/nonexistent/python3"])
def test_unusable_target_python_is_refused(tmp_path, python):
    r = run("--no-build", "--build-dir", BUILD, "--python", python, "--out", tmp_path / "d.zip")
    assert r.returncode == 1 and python in r.stderr and "Traceback" not in r.stderr
