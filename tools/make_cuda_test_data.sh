#!/bin/sh
# Writes the clips the CUDA equivalence test (tests/cpp/test_cuda_equivalence.cpp) reads, for a GPU
# host without OpenCV's videoio: the real clips as gzip-compressed C444 .y4m, two procedural
# clips, the astronaut photograph the test builds synthetic clips from, and the face cascade.
#
#   tools/make_cuda_test_data.sh [OUT_DIR]     (default tests/data/generated, which git ignores)
#
# SASL_SHARED_DIR (default ../shared beside the checkout) is where real/*.mp4 are. About 27 MiB in
# all; copy OUT_DIR to the GPU host, or point SASL_CUDA_CLIPS at it there.
set -eu
cd "$(dirname "$0")/.."
out=${1:-tests/data/generated}
shared=${SASL_SHARED_DIR:-../shared}
py=/usr/bin/python3
mkdir -p "$out"

for clip in "$shared"/real/*.mp4; do
  [ -e "$clip" ] || { echo "make_cuda_test_data: no clips in $shared/real" >&2; break; }
  stem=$(basename "$clip" .mp4)
  $py tools/make_y4m.py "$clip" --out "$out/real_$stem.y4m.gz"
done

tmp=$(mktemp -d)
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
# The same photograph as binary PPM: the stand-in imgcodecs (tools/gpu_stubs) reads only that.
[ -f "$out/astronaut.png" ] && $py -c 'import cv2, sys; cv2.imwrite(sys.argv[2], cv2.imread(sys.argv[1]))' \
    "$out/astronaut.png" "$out/astronaut.ppm"
ls -l "$out"
du -sh "$out"
