#!/usr/bin/env python3
"""Builds the native module and packs the installable Blender add-on zip.

    python3 build_addon.py [--python /usr/bin/python3] [--build-dir build] [--no-build] [--out ZIP] [-j N]

The version is CMake's project version (CMakeLists.txt); the add-on's bl_info (addon/__init__.py)
and manifest (addon/blender_manifest.toml) must carry the same one, or no zip is written. The zip
(default dist/sasl_avatar-<version>.zip) holds one folder, sasl_avatar/: the add-on's Python files, its manifest, the avatar builder, the
compiled module under native/sasl/ and, under data/, the default model and OpenCV's frontal-face
cascade. Install it with Edit > Preferences > Add-ons > Install, or
bpy.ops.preferences.addon_install(filepath=ZIP).
"""
import argparse
import ast
import glob
import os
import re
import shutil
import subprocess
import sys
import zipfile

ROOT = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(ROOT, "tools"))  # sasltools
from sasltools.atomic import atomic_path  # noqa: E402
PACKAGE = "sasl_avatar"
CASCADE = "/usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml"
MODEL = os.path.join(ROOT, "models", "default.saslmodel")
AVATAR = os.path.join(ROOT, "avatar", "build_avatar.py")

EPILOG = """\
The module is linked against the build machine's shared OpenCV and libsvm libraries (Debian 12's
libopencv-*406 and libsvm3 packages) and imports NumPy: the zip works on Debian 12 with those
packages and python3-numpy installed (Debian's Blender 3.4 runs the system Python 3.11; its
package does not pull in python3-numpy), or on another system with the same libraries and the
same Python as its Blender. For other targets build on that target, with
--python pointing at the Python its Blender runs.
"""


class BuildError(Exception):
    pass


def addon_version():
    """bl_info["version"] from addon/__init__.py, read without importing (it imports bpy)."""
    path = os.path.join(ROOT, "addon", "__init__.py")
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "bl_info" for t in node.targets):
            info = ast.literal_eval(node.value)
            return ".".join(str(v) for v in info["version"])
    raise BuildError(f"{path} has no bl_info")


def project_version():
    """The VERSION of project() in CMakeLists.txt: the one version of the product."""
    path = os.path.join(ROOT, "CMakeLists.txt")
    m = re.search(r"^project\(\s*\w+\s+VERSION\s+([0-9.]+)", open(path, encoding="utf-8").read(), re.M)
    if not m:
        raise BuildError(f"{path} has no project(... VERSION ...)")
    return m.group(1)


def manifest_version():
    """version = "..." of addon/blender_manifest.toml (Python 3.11's tomllib is not everywhere)."""
    path = os.path.join(ROOT, "addon", "blender_manifest.toml")
    m = re.search(r'^version\s*=\s*"([^"]*)"', open(path, encoding="utf-8").read(), re.M)
    if not m:
        raise BuildError(f"{path} has no version")
    return m.group(1)


def checked_version():
    """CMake's project version, once bl_info and the manifest are known to say the same."""
    version = project_version()
    for what, v in (("addon/__init__.py bl_info", addon_version()), ("addon/blender_manifest.toml", manifest_version())):
        if v != version:
            raise BuildError(f"{what} says version {v}, CMakeLists.txt's project() {version}: make them the same")
    return version


def ext_suffix(python):
    """The extension-module suffix of the target Python (e.g. .cpython-311-x86_64-linux-gnu.so)."""
    try:
        r = subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_config_var('EXT_SUFFIX'))"],
                           capture_output=True, text=True, timeout=60)
    except OSError as e:
        raise BuildError(f"cannot run the target Python {python}: {e}") from None
    if r.returncode != 0 or not r.stdout.strip():
        raise BuildError(f"cannot query the target Python {python}: {r.stderr.strip()}")
    return r.stdout.strip()


def build(build_dir, python, jobs):
    cmake = shutil.which("cmake")
    if not cmake:
        raise BuildError("cmake not found (apt-get install cmake, or see tools/install_deps.sh)")
    configure = [cmake, "-S", ROOT, "-B", build_dir, "-DCMAKE_BUILD_TYPE=Release", f"-DSASL_PYTHON={python}"]
    compile_ = [cmake, "--build", build_dir, "--target", "_core", "-j", str(jobs)]
    for cmd in (configure, compile_):
        print("+ " + " ".join(cmd), flush=True)
        if subprocess.run(cmd).returncode != 0:
            raise BuildError("the CMake " + ("configure" if cmd is configure else "build") + " step failed (see above)")


def find_module(build_dir, suffix):
    pkg = os.path.join(build_dir, "python", "sasl")
    init = os.path.join(pkg, "__init__.py")
    so = os.path.join(pkg, "_core" + suffix)
    if not os.path.isfile(init) or not os.path.isfile(so):
        others = sorted(os.path.basename(p) for p in glob.glob(os.path.join(pkg, "_core*.so")))
        hint = f" (found {', '.join(others)}: built for another Python?)" if others else ""
        raise BuildError(f"the native module {so} is missing{hint}; build it (drop --no-build) or pass the "
                         "--python it was built for")
    return init, so


def contents(build_dir, python):
    """(source path, path inside the zip) for every packed file."""
    for path, what in ((MODEL, "the default model (tools/make_default_model.sh)"),
                       (CASCADE, "OpenCV's face cascade (apt-get install opencv-data)"),
                       (AVATAR, "the avatar's build script, shipped as avatar_builder.py")):
        if not os.path.isfile(path):
            raise BuildError(f"{path} is missing: {what}")
    init, so = find_module(build_dir, ext_suffix(python))
    files = []
    addon = os.path.join(ROOT, "addon")
    for pattern in ("*.py", os.path.join("core", "*.py")):
        for p in sorted(glob.glob(os.path.join(addon, pattern))):
            files.append((p, os.path.relpath(p, addon)))
    manifest = os.path.join(addon, "blender_manifest.toml")
    if not os.path.isfile(manifest):
        raise BuildError(f"{manifest} is missing")
    files.append((manifest, "blender_manifest.toml"))
    files.append((AVATAR, "avatar_builder.py"))
    files += [(init, "native/sasl/__init__.py"), (so, "native/sasl/" + os.path.basename(so)),
              (MODEL, "data/default.saslmodel"), (CASCADE, "data/" + os.path.basename(CASCADE))]
    return [(src, PACKAGE + "/" + dst.replace(os.sep, "/")) for src, dst in files]


def write_zip(out, files):
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with atomic_path(out) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        for src, dst in files:
            z.write(src, dst)
            shown = os.path.relpath(src, ROOT) if src.startswith(ROOT + os.sep) else src
            print(f"  {dst}  ({os.path.getsize(src):,} bytes, from {shown})")


def main(argv=None):
    p = argparse.ArgumentParser(description="Build the native module and pack the SASL Avatar add-on zip.",
                                epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--python", default="/usr/bin/python3",
                   help="the Python the module is built for: the one your Blender runs (default %(default)s; "
                        "use one --build-dir per Python)")
    p.add_argument("--build-dir", default="", help="CMake build folder (default: build/ in the project root)")
    p.add_argument("--no-build", action="store_true", help="reuse the module already in the build folder")
    p.add_argument("--out", default="", help="the zip to write (default dist/sasl_avatar-<version>.zip)")
    p.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 1, help="parallel build jobs")
    args = p.parse_args(argv)
    build_dir = os.path.abspath(args.build_dir) if args.build_dir else os.path.join(ROOT, "build")
    try:
        version = checked_version()
        out = os.path.abspath(args.out) if args.out else os.path.join(ROOT, "dist", f"{PACKAGE}-{version}.zip")
        if not args.no_build:
            build(build_dir, args.python, args.jobs)
        files = contents(build_dir, args.python)
        print(f"packing {PACKAGE} {version} into {out}:")
        write_zip(out, files)
    except BuildError as e:
        print("build_addon: error: " + str(e), file=sys.stderr)
        return 1
    print(f"wrote {out}: {len(files)} files, {os.path.getsize(out):,} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
