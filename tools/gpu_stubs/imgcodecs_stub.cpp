// Stand-in for libopencv_imgcodecs.so.406 on the GPU machine (its closure, GDAL included, is
// 180 MB): reading gives an empty image (tests that need a PNG skip), writing fails.
#include <opencv2/imgcodecs.hpp>

namespace cv {
Mat imread(const String&, int) { return Mat(); }
bool imwrite(const String&, InputArray, const std::vector<int>&) { return false; }
}  // namespace cv
