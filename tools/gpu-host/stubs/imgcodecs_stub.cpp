// Stand-in for libopencv_imgcodecs.so.406 on a GPU host without Debian's OpenCV (tools/gpu-host),
// so that the binaries load without imgcodecs' closure (GDAL and more). Reading knows one format:
// binary PPM (P6, 8-bit), read for a .ppm path or, for any other path, from the .ppm of the same
// name beside it (tools/gpu-host/make_data.sh writes astronaut.ppm beside astronaut.png), so tests
// that build clips from a photograph run there too.
// Anything else gives an empty image (those tests skip); writing fails.
#include <cstdio>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

namespace cv {
namespace {

// One header number, skipping white space and # comments.
bool ppm_number(std::FILE* f, int& value) {
  int c = std::fgetc(f);
  for (;;) {
    while (c == ' ' || c == '\t' || c == '\n' || c == '\r') c = std::fgetc(f);
    if (c != '#') break;
    while (c != '\n' && c != EOF) c = std::fgetc(f);
  }
  if (c < '0' || c > '9') return false;
  value = 0;
  while (c >= '0' && c <= '9') {
    value = value * 10 + (c - '0');
    if (value > 1 << 20) return false;
    c = std::fgetc(f);
  }
  return true;  // the one white-space character after the number has been read
}

Mat read_ppm(const std::string& path, int flags) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return Mat();
  Mat out;
  int w = 0, h = 0, maxval = 0;
  if (std::fgetc(f) == 'P' && std::fgetc(f) == '6' && ppm_number(f, w) && ppm_number(f, h) && ppm_number(f, maxval) &&
      w > 0 && h > 0 && maxval == 255) {
    Mat rgb(h, w, CV_8UC3);
    if (std::fread(rgb.data, 1, rgb.total() * 3, f) == rgb.total() * 3) {
      out.create(h, w, CV_8UC3);
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
          const Vec3b p = rgb.at<Vec3b>(y, x);
          out.at<Vec3b>(y, x) = Vec3b(p[2], p[1], p[0]);  // BGR, as imread gives
        }
      if (flags == IMREAD_GRAYSCALE) {
        Mat grey(h, w, CV_8U);  // cv::cvtColor lives in imgproc, which this stand-in does not link
        for (int y = 0; y < h; ++y)
          for (int x = 0; x < w; ++x) {
            const Vec3b p = out.at<Vec3b>(y, x);
            grey.at<uchar>(y, x) = saturate_cast<uchar>(0.114 * p[0] + 0.587 * p[1] + 0.299 * p[2]);
          }
        out = grey;
      }
    }
  }
  std::fclose(f);
  return out;
}

}  // namespace

Mat imread(const String& path, int flags) {
  const std::string p = path;
  const size_t dot = p.find_last_of('.');
  const size_t slash = p.find_last_of('/');
  const std::string ppm = dot == std::string::npos || (slash != std::string::npos && dot < slash) ? p + ".ppm"
                                                                                               : p.substr(0, dot) + ".ppm";
  return read_ppm(ppm, flags);
}

bool imwrite(const String&, InputArray, const std::vector<int>&) { return false; }
}  // namespace cv
