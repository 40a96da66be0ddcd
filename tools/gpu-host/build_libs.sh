#!/usr/bin/env bash
# Builds the two stand-in OpenCV libraries (stubs/: videoio, imgcodecs) into DIR (default
# tools/gpu-host/lib) and copies there the real shared libraries the binaries need besides them
# (OpenCV core, imgproc, video, objdetect and their closure, libsvm, gtest), leaving out what every
# Linux has (glibc, libstdc++). Run it on the Debian machine that built the binaries.
# Usage: tools/gpu-host/build_libs.sh [DIR] [BINARY...]   (binaries default: build/bin/sasl build/bin/sasl_unit_tests)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
cd "$here/../.."
dir=${1:-$here/lib}; shift || true
bins=("$@"); [ ${#bins[@]} -gt 0 ] || bins=(build/bin/sasl build/bin/sasl_unit_tests)
mkdir -p "$dir"
flags=$(pkg-config --cflags opencv4)
g++ -std=c++17 -O2 -shared -fPIC $flags -Wl,-soname,libopencv_videoio.so.406 -o "$dir/libopencv_videoio.so.406" "$here/stubs/videoio_stub.cpp" -lopencv_core
g++ -std=c++17 -O2 -shared -fPIC $flags -Wl,-soname,libopencv_imgcodecs.so.406 -o "$dir/libopencv_imgcodecs.so.406" "$here/stubs/imgcodecs_stub.cpp" -lopencv_core
skip='^(linux-vdso|libc\.so|libm\.so|libpthread|libdl\.so|librt\.so|ld-linux|libstdc\+\+|libgcc_s|libopencv_videoio|libopencv_imgcodecs)'
for b in "${bins[@]}"; do
  LD_LIBRARY_PATH=$dir ldd "$b" | awk '/=>/ {print $1, $3}' | while read -r name path; do
    [[ $name =~ $skip ]] && continue
    [ -e "$dir/$name" ] || cp -L "$path" "$dir/$name"
  done
done
du -sh "$dir"
