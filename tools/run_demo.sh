#!/usr/bin/env bash
# The project's main job (README): installs what is missing, builds, and animates the avatar from
# the bundled clip with the bundled default model, writing out/demo/demo_signer.{blend,csv,mp4}.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install_deps.sh
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release
cmake --build build -j "$(nproc)"
out=${1:-out/demo}
mkdir -p "$out"
blender -b --factory-startup --python-exit-code 1 -P addon/headless.py -- \
  animate examples/demo_signer.mp4 --out "$out" --model models/default.saslmodel --render
ls -l "$out"
