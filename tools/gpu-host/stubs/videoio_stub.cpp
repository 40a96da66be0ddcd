// Stand-in for libopencv_videoio.so.406 on a GPU host without Debian's OpenCV (tools/gpu-host),
// so that the binaries load without videoio's FFmpeg/GStreamer closure. Every capture fails to
// open: sasl reads .y4m there (its own reader) and says "not a video file OpenCV can open" otherwise.
// Never installed or used on a Debian machine.
#include <opencv2/videoio.hpp>

namespace cv {
VideoCapture::VideoCapture() : throwOnFail(false) {}
VideoCapture::~VideoCapture() {}
bool VideoCapture::open(const String&, int) { return false; }
bool VideoCapture::open(const String&, int, const std::vector<int>&) { return false; }
bool VideoCapture::open(int, int) { return false; }
bool VideoCapture::open(int, int, const std::vector<int>&) { return false; }
bool VideoCapture::isOpened() const { return false; }
void VideoCapture::release() {}
bool VideoCapture::grab() { return false; }
bool VideoCapture::retrieve(OutputArray, int) { return false; }
VideoCapture& VideoCapture::operator>>(Mat&) { return *this; }
VideoCapture& VideoCapture::operator>>(UMat&) { return *this; }
bool VideoCapture::read(OutputArray) { return false; }
bool VideoCapture::set(int, double) { return false; }
double VideoCapture::get(int) const { return 0; }
}  // namespace cv
