#!/usr/bin/env bash
# Rebuilds the provisional default model, models/default.saslmodel, from procedurally generated
# clips (tools/make_procedural_clip.py): several seeds, backgrounds, shirts, sleeves and sizes,
# extracted with the `default` preset, then both wrist SVMs trained with a cross-validated grid
# search around the thesis's C and gamma. About 2 minutes on a 2-core machine.
# Usage: tools/make_default_model.sh [OUT.saslmodel]   (needs build/bin/sasl)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-models/default.saslmodel}
sasl=build/bin/sasl
[ -x "$sasl" ] || { echo "make_default_model: build first (cmake --build build)" >&2; exit 1; }
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
clips=(
  "101 --background plain --shirt navy --sleeves short"
  "102 --background textured --shirt maroon --sleeves bare"
  "103 --background plain --shirt black --sleeves short --speed 1.3"
  "104 --background textured --shirt #305030 --sleeves bare --speed 0.8"
  "105 --background plain --shirt navy --sleeves bare --width 320 --height 240"
)
data=()
for spec in "${clips[@]}"; do
  set -- $spec
  seed=$1; shift
  echo "clip seed $seed: $*"
  /usr/bin/python3 tools/make_procedural_clip.py --seed "$seed" --frames 400 "$@" --quiet \
    --out "$work/c$seed.mp4" --labels "$work/c$seed.csv"
  "$sasl" extract "$work/c$seed.mp4" --preset default --out "$work/c$seed.saslfeat" --quiet
  data+=(--data "$work/c$seed.saslfeat" "$work/c$seed.csv")
done
start=$(date +%s)
"$sasl" train "${data[@]}" --out "$out" --grid-search --log2c 5,11,3 --log2g -13,-7,3 --folds 3 \
  --info "provisional default model: 5 procedural clips (tools/make_default_model.sh), preset default" \
  2>&1
echo "trained in $(( $(date +%s) - start )) s; $(du -h "$out" | cut -f1) $out"
