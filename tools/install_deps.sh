#!/usr/bin/env bash
# Installs the Debian 12 packages the project needs, only those that are missing.
# Needs root (as on the project's machines and CI); prints what it installs.
set -euo pipefail
packages=(
  build-essential cmake pkg-config
  libopencv-dev opencv-data            # OpenCV (videoio, objdetect, imgproc) and its Haar cascades
  libsvm-dev libsvm-tools              # libsvm (and its grid.py for comparison)
  zlib1g-dev                           # gzip-compressed model files
  pybind11-dev python3-dev python3-numpy python3-pytest python3-opencv python3-skimage
  libgtest-dev
  blender                              # Debian's Blender 3.4 (Python 3.11)
  xvfb xdotool                         # Blender tests in a real window (Esc, the camera view)
  ffmpeg                               # H.264 for generated clips and renders
  slurm-wlm munge                      # tests/python/test_slurm.py's one-machine Slurm cluster (root)
  clang libclang-rt-dev                # the sanitizer build and the libFuzzer targets
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps: all ${#packages[@]} packages present"
  exit 0
fi
echo "install_deps: installing ${missing[*]}"
SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
$SUDO apt-get update
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
