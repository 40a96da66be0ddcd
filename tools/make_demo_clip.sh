#!/usr/bin/env bash
# Regenerates the bundled demo clip examples/demo_signer.mp4 (+ its exact labels). A second or two.
set -euo pipefail
cd "$(dirname "$0")/.."
/usr/bin/python3 tools/make_procedural_clip.py --seed 7 --frames 90 --crf 32 --noise 1 \
  --out examples/demo_signer.mp4 --labels examples/demo_signer.csv --quiet
