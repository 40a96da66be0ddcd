#!/usr/bin/env bash
# Screenshots of the add-on in a real Blender window at the default layout (1920x1080, default
# sidebar width), under a virtual display: docs/images/calibrate_panel.png and
# docs/images/confidence_graph.png (tools/screenshots.py says what each shows). Needs xvfb, xdotool
# and imagemagick (apt-get install xvfb xdotool imagemagick), a built module (build/python) and
# Blender. About 30 s.
#
#   tools/make_screenshots.sh [OUT_DIR]      (default docs/images)
# Also the getting-started pictures docs/images/start_*.png (tools/screenshots.py ... start), at 2/3
# of the window's size.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/images}
for tool in Xvfb xdotool convert blender; do
  command -v "$tool" > /dev/null || { echo "make_screenshots: $tool not found (apt-get install xvfb xdotool imagemagick blender)" >&2; exit 1; }
done
display=:$((90 + RANDOM % 9))
Xvfb "$display" -screen 0 1920x1080x24 -nolisten tcp > /dev/null 2>&1 &
xvfb=$!
trap 'kill $xvfb 2> /dev/null || true' EXIT
sleep 2
tmp=$(mktemp -d)
for mode in calibrate start cancel live; do
  # Blender's own exit code is 1 after any Esc press in its window (it keeps the key as a break
  # request until it quits), so the cancel pictures' run is judged by its pictures.
  DISPLAY=$display PYTHONPATH=build/python timeout 300 blender --factory-startup -P tools/screenshots.py -- "$tmp" $mode \
    > "$tmp/blender.log" 2>&1 || [ "$mode" = cancel ] || { tail -20 "$tmp/blender.log" >&2; exit 1; }
done
[ -f "$tmp/cancel_done.png" ] || { tail -20 "$tmp/blender.log" >&2; exit 1; }
# Installing the zip, as a user does, into a home of its own (the picture shows a user's usual paths;
# this machine's Blender settings stay as they were).
[ -f dist/sasl_avatar-*.zip ] 2> /dev/null || /usr/bin/python3 build_addon.py > "$tmp/build_addon.log"
home=/home/user
made_home=0
[ -d "$home" ] || { mkdir -p "$home" && made_home=1; }
if [ -z "$(ls -A "$home" 2> /dev/null)" ] || [ "$made_home" = 1 ]; then
  DISPLAY=$display HOME=$home timeout 300 blender --factory-startup -P tools/screenshots.py -- "$tmp" prefs \
    > "$tmp/blender.log" 2>&1 || { tail -20 "$tmp/blender.log" >&2; exit 1; }
  rm -rf "$home/.config" "$home/.cache" "$home/.local"
  [ "$made_home" = 1 ] && rmdir "$home"
else
  echo "make_screenshots: $home is in use: no picture of the Preferences" >&2
fi
for f in "$tmp"/start_*.png "$tmp"/live_*.png; do convert "$f" -resize 1280x "$f"; done
for f in "$tmp"/cancel_*.png; do convert "$f" -crop 520x330+1080+60 +repage "$f"; done  # the sidebar
mkdir -p "$out"
for f in "$tmp"/*.png; do
  convert "$f" -colors 256 "PNG8:$out/$(basename "$f")"   # UI pictures: a palette keeps them sharp and small
  echo "make_screenshots: wrote $out/$(basename "$f")"
done
rm -rf "$tmp"
