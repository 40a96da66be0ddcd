#!/bin/sh
# Writes the files the CUDA tests and benchmarks read on a GPU host without Debian's OpenCV (no
# videoio, no opencv-data): the real clips as gzip-compressed C444 .y4m, two procedural clips, the
# astronaut photograph the tests build synthetic clips from (PNG, and PPM for the stand-in
# imgcodecs), and the face cascade. Run it on the Debian machine that built the binaries.
#
#   tools/gpu-host/make_data.sh [OUT_DIR]     (default tools/gpu-host/data, which git ignores)
#
# SASL_SHARED_DIR (default ../shared beside the checkout) is where real/*.mp4 are. About 27 MiB in
# all. The tests read the folder named by SASL_CUDA_CLIPS (run_tests.sh sets it to this one).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
cd "$here/../.."
out=${1:-$here/data}
shared=${SASL_SHARED_DIR:-../shared}
py=/usr/bin/python3
mkdir -p "$out"

for clip in "$shared"/real/*.mp4; do
  [ -e "$clip" ] || { echo "make_data: no clips in $shared/real" >&2; break; }
  stem=$(basename "$clip" .mp4)
  $py tools/make_y4m.py "$clip" --out "$out/real_$stem.y4m.gz"
done

tmp=$(mktemp -d "$here/tmp.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
# Two procedural clips (sensor noise keeps them from compressing much: kept short).
$py tools/make_procedural_clip.py --quiet --seed 1 --frames 20 --y4m "$tmp/p1.y4m"
gzip -6 -c "$tmp/p1.y4m" > "$out/procedural_seed1_640x480.y4m.gz.tmp"
mv "$out/procedural_seed1_640x480.y4m.gz.tmp" "$out/procedural_seed1_640x480.y4m.gz"
$py tools/make_procedural_clip.py --quiet --seed 3 --frames 36 --width 320 --height 240 --background textured \
    --sleeves bare --shirt maroon --y4m "$tmp/p3.y4m"
gzip -6 -c "$tmp/p3.y4m" > "$out/procedural_seed3_320x240.y4m.gz.tmp"
mv "$out/procedural_seed3_320x240.y4m.gz.tmp" "$out/procedural_seed3_320x240.y4m.gz"

# The face cascade (a GPU host without Debian's OpenCV has no opencv-data).
for cascade in /usr/share/opencv4/haarcascades/haarcascade_frontalface_alt2.xml \
               /usr/share/opencv/haarcascades/haarcascade_frontalface_alt2.xml; do
  if [ -f "$cascade" ]; then cp "$cascade" "$out/"; break; fi
done
for photo in /usr/lib/python3/dist-packages/skimage/data/astronaut.png /usr/share/skimage/data/astronaut.png; do
  if [ -f "$photo" ]; then cp "$photo" "$out/astronaut.png"; break; fi
done
# The same photograph as binary PPM: the stand-in imgcodecs (stubs/) reads only that.
[ -f "$out/astronaut.png" ] && $py -c 'import cv2, sys; cv2.imwrite(sys.argv[2], cv2.imread(sys.argv[1]))' \
    "$out/astronaut.png" "$out/astronaut.ppm"
ls -l "$out"
du -sh "$out"
