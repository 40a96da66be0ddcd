// The GPU face detector (cuda/face_detect.hpp) against OpenCV's own cv::CascadeClassifier.
//
// CudaFaceHostPort.* need no GPU: they prove the host port of OpenCV's CPU scan (the window
// evaluation code the kernel runs too) gives OpenCV's raw hits and grouped faces exactly.
// CudaFaceGpu.* run the GPU path and skip without a CUDA device.
//
// Frames: the astronaut photo (also pasted into webcam-sized frames), synthetic images, and frames
// of the clips found by clip_dirs(): .mp4 through OpenCV's videoio, .y4m and .y4m.gz without it
// (tools/gpu-host/make_data.sh makes those for a GPU host without videoio).
#ifdef SASL_HAVE_CUDA  // built with CUDA (face_detect.hpp comes with sasl_cuda)

#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <random>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include <opencv2/core/ocl.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/objdetect.hpp>

#include "face_detect.hpp"
#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/video.hpp"
#include "clips.hpp"
#include "test_paths.hpp"

#if __has_include(<cuda_runtime.h>)
#include <cuda_runtime.h>
#define SASL_TEST_HAVE_CUDART 1
#endif

namespace {

namespace fs = std::filesystem;
using sasl::cuda::CascadeDetector;

// An installed OpenCV cascade, else a copy in $SASL_CUDA_CLIPS (a GPU host without opencv-data).
std::string cascade_path(const std::string& name) {
  for (const char* dir : {"/usr/share/opencv4/haarcascades/", "/usr/share/opencv/haarcascades/",
                          "/usr/local/share/opencv4/haarcascades/"}) {
    const std::string p = std::string(dir) + name;
    if (fs::exists(p)) return p;
  }
  const std::string carried = sasl_test::carried_dir();
  if (!carried.empty() && fs::exists(carried + "/" + name)) return carried + "/" + name;
  return "";
}

std::string alt2() { return cascade_path("haarcascade_frontalface_alt2.xml"); }

struct Frame {
  std::string name;
  cv::Mat grey;
};

// Where test clips may be: $SASL_FACE_CLIPS, $SASL_CUDA_CLIPS (tools/gpu-host/make_data.sh: the
// real clips as real_<name>.y4m.gz for machines without videoio) and the real clips' folder
// (sasl_test::real_dir(), the .mp4 originals).
std::vector<fs::path> clip_dirs() {
  std::vector<fs::path> dirs;
  for (const char* env : {"SASL_FACE_CLIPS", "SASL_CUDA_CLIPS"})
    if (const char* v = std::getenv(env)) dirs.emplace_back(v);
  if (!sasl_test::real_dir().empty()) dirs.emplace_back(sasl_test::real_dir());
  return dirs;
}

using sasl_test::clip_key;
using sasl_test::ends_with;

// Up to per_clip frames of a clip, every `every`-th, in grey; a .y4m.gz is inflated to a temporary
// .y4m first. Empty when it cannot be read here (an .mp4 without videoio, a .gz without zlib).
std::vector<cv::Mat> clip_frames(const fs::path& clip, int every, int per_clip) {
  std::vector<cv::Mat> out;
  try {
    for (const cv::Mat& bgr : sasl_test::read_clip(clip, per_clip, every)) {
      cv::Mat grey;
      cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
      out.push_back(grey);
    }
  } catch (const sasl::Error&) {
    out.clear();
  }
  return out;
}

// Up to `per_clip` frames from each clip found (each clip once), every `every`-th frame.
void add_clip_frames(int every, int per_clip, std::vector<Frame>& out) {
  std::set<std::string> done;
  for (const fs::path& dir : clip_dirs()) {
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) continue;
    std::vector<fs::path> clips;
    for (const auto& e : fs::directory_iterator(dir, ec)) {
      const std::string n = e.path().filename().string();
      if (ends_with(n, ".mp4") || ends_with(n, ".y4m") || ends_with(n, ".y4m.gz")) clips.push_back(e.path());
    }
    std::sort(clips.begin(), clips.end());
    for (const fs::path& clip : clips) {
      if (done.count(clip_key(clip))) continue;
      const std::vector<cv::Mat> grey = clip_frames(clip, every, per_clip);
      if (grey.empty()) continue;
      done.insert(clip_key(clip));
      for (size_t i = 0; i < grey.size(); ++i)
        out.push_back({clip.filename().string() + "#" + std::to_string(i * static_cast<size_t>(every)), grey[i]});
    }
  }
}

std::string astronaut_path() {
  std::vector<fs::path> candidates;
  if (std::string(SASL_ASTRONAUT_PNG).size()) candidates.emplace_back(SASL_ASTRONAUT_PNG);
  for (const fs::path& dir : clip_dirs()) {
    candidates.push_back(dir / "astronaut.png");
    candidates.push_back(dir / "astronaut.ppm");  // a GPU host may carry only this copy
  }
  for (const fs::path& p : candidates) {
    std::error_code ec;
    if (fs::exists(p, ec)) return p.string();
  }
  return "";
}

cv::Mat astronaut_grey() {
  const std::string p = astronaut_path();
  return p.empty() ? cv::Mat() : cv::imread(p, cv::IMREAD_GRAYSCALE);
}

std::vector<Frame> test_frames(int every, int per_clip) {
  std::vector<Frame> frames;
  const cv::Mat a = astronaut_grey();
  if (!a.empty()) {
    frames.push_back({"astronaut", a});
    cv::Mat small;
    cv::resize(a, small, {320, 240}, 0, 0, cv::INTER_AREA);
    frames.push_back({"astronaut@320x240", small});
    // The photo pasted into webcam-sized frames at several sizes and places, over blurred noise:
    // real faces of many sizes without any video file.
    for (int k = 0; k < 4; ++k) {
      cv::Mat canvas(k % 2 ? 360 : 480, 640, CV_8U);
      cv::randu(canvas, 0, 256);
      cv::GaussianBlur(canvas, canvas, {0, 0}, 3);
      const int side = 150 + 70 * k;
      cv::Mat face;
      cv::resize(a, face, {side, side}, 0, 0, cv::INTER_AREA);
      const cv::Rect where(std::min(40 + 110 * k, canvas.cols - side), std::min(10 + 25 * k, canvas.rows - side), side,
                           side);
      face.copyTo(canvas(where));
      frames.push_back({"astronaut-pasted-" + std::to_string(k), canvas});
    }
  }
  cv::Mat noise(240, 320, CV_8U);
  cv::randu(noise, 0, 256);
  frames.push_back({"noise", noise});
  frames.push_back({"flat", cv::Mat(200, 300, CV_8U, cv::Scalar(128))});
  cv::Mat gradient(181, 263, CV_8U);  // odd sizes
  for (int y = 0; y < gradient.rows; ++y)
    for (int x = 0; x < gradient.cols; ++x) gradient.at<uchar>(y, x) = static_cast<uchar>((x * 3 + y * 5) % 256);
  frames.push_back({"gradient", gradient});
  add_clip_frames(every, per_clip, frames);
  return frames;
}

int clip_frame_count(const std::vector<Frame>& frames) {
  return static_cast<int>(std::count_if(frames.begin(), frames.end(),
                                        [](const Frame& f) { return f.name.find('#') != std::string::npos; }));
}

// Search settings: detectMultiScale's defaults, the CPU backend's (scale 1.1, min 12% of the
// height, max sqrt(1/8) of each side), one band of its biggest-face-first scan, a single scale
// between two precomputed ones (minSize == maxSize), and coarser and finer scale steps.
struct Settings {
  double scale;
  int min_neighbors;
  cv::Size min_size, max_size;
};

std::vector<Settings> settings_for(cv::Size frame) {
  const int min_side = std::max(1, static_cast<int>(std::lround(0.12 * frame.height)));
  const cv::Size max_size(static_cast<int>(0.353553 * frame.width), static_cast<int>(0.353553 * frame.height));
  return {
      {1.1, 3, {0, 0}, {0, 0}},
      {1.1, 3, {min_side, min_side}, max_size},
      {1.1, 3, {min_side + 10, min_side + 10}, {min_side + 31, min_side + 31}},
      {1.1, 2, {61, 61}, {61, 61}},
      {1.25, 1, {30, 30}, {0, 0}},
      {1.05, 4, {40, 40}, {90, 90}},
      {2.0, 2, {0, 0}, {0, 0}},  // scales exactly 2 and 4 (ystep 1 from scale 2 on; 2:1 resizes)
  };
}

bool rect_less(const cv::Rect& a, const cv::Rect& b) {
  return std::tie(a.x, a.y, a.width, a.height) < std::tie(b.x, b.y, b.width, b.height);
}

std::vector<cv::Rect> sorted(std::vector<cv::Rect> v) {
  std::sort(v.begin(), v.end(), rect_less);
  return v;
}

std::vector<cv::Rect> opencv_faces(cv::CascadeClassifier& cc, const cv::Mat& grey, const Settings& s, int min_neighbors) {
  std::vector<cv::Rect> faces;
  cc.detectMultiScale(grey, faces, s.scale, min_neighbors, 0, s.min_size, s.max_size);
  return sorted(faces);
}

bool have_gpu() { return !sasl::cuda_devices().empty(); }

class CudaFace : public ::testing::Test {
 protected:
  void SetUp() override {
    cv::ocl::setUseOpenCL(false);  // OpenCV's CPU path is the reference
    if (alt2().empty()) GTEST_SKIP() << "haarcascade_frontalface_alt2.xml not installed (Debian opencv-data)";
  }
};

class CudaFaceHostPort : public CudaFace {};
class CudaFaceGpu : public CudaFace {
 protected:
  void SetUp() override {
    CudaFace::SetUp();
    if (IsSkipped()) return;
    if (!have_gpu()) GTEST_SKIP() << "no CUDA device";
  }
};

}  // namespace

// ---------------------------------------------------------------------------------------------
// Host port (no GPU)

TEST_F(CudaFaceHostPort, RawCandidatesEqualOpenCVs) {
  CascadeDetector det(alt2());
  cv::CascadeClassifier cc(alt2());
  ASSERT_FALSE(cc.empty());
  const std::vector<Frame> frames = test_frames(20, 4);
  int runs = 0, identical = 0;
  size_t hits = 0;
  for (const Frame& f : frames)
    for (const Settings& s : settings_for(f.grey.size())) {
      // min_neighbors = 0: detectMultiScale returns the raw hits (clipped to the image).
      const auto theirs = opencv_faces(cc, f.grey, s, 0);
      const auto mine = sorted(CascadeDetector::group(det.candidates_host(f.grey, s.scale, s.min_size, s.max_size), 0,
                                                      f.grey.size()));
      ++runs;
      hits += theirs.size();
      if (theirs == mine) ++identical;
      else ADD_FAILURE() << f.name << " scale " << s.scale << " min " << s.min_size << " max " << s.max_size
                         << ": OpenCV " << theirs.size() << " raw hits, host port " << mine.size();
    }
  std::printf("[host port] raw hits identical on %d of %d frame/setting runs (%zu OpenCV hits, %d clip frames)\n",
              identical, runs, hits, clip_frame_count(frames));
}

TEST_F(CudaFaceHostPort, GroupedFacesEqualOpenCVs) {
  CascadeDetector det(alt2());
  cv::CascadeClassifier cc(alt2());
  const std::vector<Frame> frames = test_frames(9, 6);
  int runs = 0, identical = 0, with_faces = 0;
  for (const Frame& f : frames)
    for (const Settings& s : settings_for(f.grey.size())) {
      const auto theirs = opencv_faces(cc, f.grey, s, s.min_neighbors);
      const auto mine = sorted(det.detect_host(f.grey, s.scale, s.min_neighbors, s.min_size, s.max_size));
      ++runs;
      with_faces += !theirs.empty();
      if (theirs == mine) ++identical;
      else ADD_FAILURE() << f.name << " scale " << s.scale << " min " << s.min_size << " max " << s.max_size
                         << ": OpenCV " << theirs.size() << " faces, host port " << mine.size();
    }
  std::printf("[host port] faces identical on %d of %d runs (%d with faces, %d clip frames)\n", identical, runs,
              with_faces, clip_frame_count(frames));
}

TEST_F(CudaFaceHostPort, OtherFrontalCascadesAndTheOldFormatAgree) {
  // alt_tree has deeper trees, default has three-rectangle features throughout; the licence plate
  // cascade is in the old Haar format (converted on load) with a 64x16 window.
  std::vector<Frame> frames;
  for (Frame& f : test_frames(60, 1))  // the photo, one pasted copy, one odd-sized image, one frame a clip
    if (f.name == "astronaut" || f.name == "astronaut-pasted-0" || f.name == "gradient" ||
        f.name.find('#') != std::string::npos)
      frames.push_back(std::move(f));
  for (const char* name : {"haarcascade_frontalface_default.xml", "haarcascade_frontalface_alt_tree.xml",
                           "haarcascade_licence_plate_rus_16stages.xml"}) {
    const std::string path = cascade_path(name);
    if (path.empty()) continue;
    CascadeDetector det(path);
    cv::CascadeClassifier cc(path);
    ASSERT_FALSE(cc.empty()) << name;
    EXPECT_EQ(det.window_size(), cc.getOriginalWindowSize()) << name;
    for (const Frame& f : frames) {
      const Settings s{1.1, 3, {0, 0}, {0, 0}};
      EXPECT_EQ(opencv_faces(cc, f.grey, s, 0),
                sorted(CascadeDetector::group(det.candidates_host(f.grey, s.scale, s.min_size, s.max_size), 0,
                                              f.grey.size())))
          << name << " " << f.name;
      EXPECT_EQ(opencv_faces(cc, f.grey, s, 3), sorted(det.detect_host(f.grey, 1.1, 3, {}, {}))) << name << " " << f.name;
    }
  }
}

TEST_F(CudaFaceHostPort, EdgeCasesBehaveLikeOpenCV) {
  CascadeDetector det(alt2());
  cv::CascadeClassifier cc(alt2());
  for (const cv::Size size : {cv::Size(19, 40), cv::Size(20, 20), cv::Size(21, 23), cv::Size(45, 44)}) {
    cv::Mat img(size, CV_8U);
    cv::randu(img, 0, 256);
    const Settings s{1.1, 0, {0, 0}, {0, 0}};
    EXPECT_EQ(opencv_faces(cc, img, s, 0),
              sorted(CascadeDetector::group(det.candidates_host(img, 1.1, {}, {}), 0, img.size())))
        << size;
  }
  // A colour image is converted the way detectMultiScale converts it.
  if (!astronaut_path().empty()) {
    const cv::Mat bgr = cv::imread(astronaut_path());
    if (!bgr.empty()) {
      std::vector<cv::Rect> theirs;
      cc.detectMultiScale(bgr, theirs, 1.1, 3, 0, {}, {});
      EXPECT_EQ(sorted(theirs), sorted(det.detect_host(bgr, 1.1, 3, {}, {})));
      EXPECT_FALSE(theirs.empty());
    }
  }
  EXPECT_THROW(det.detect_host(cv::Mat(), 1.1, 3, {}, {}), sasl::Error);
  EXPECT_THROW(det.detect_host(cv::Mat(50, 50, CV_8U), 1.0, 3, {}, {}), sasl::Error);
  EXPECT_THROW(det.detect_host(cv::Mat(50, 50, CV_16U), 1.1, 3, {}, {}), sasl::Error);
}

TEST_F(CudaFaceHostPort, RefusesWhatItCannotRunExactly) {
  EXPECT_THROW(CascadeDetector("/nonexistent/cascade.xml"), sasl::Error);
  const std::string tilted = cascade_path("haarcascade_eye_tree_eyeglasses.xml");
  if (!tilted.empty()) {
    try {
      CascadeDetector d(tilted);
      ADD_FAILURE() << "a cascade with tilted features was accepted";
    } catch (const sasl::Error& e) {
      EXPECT_NE(std::string(e.what()).find("tilted"), std::string::npos) << e.what();
    }
  }
  for (const char* lbp : {"/usr/share/opencv4/lbpcascades/lbpcascade_frontalface.xml",
                          "/usr/share/opencv4/lbpcascades/lbpcascade_frontalface_improved.xml"})
    if (fs::exists(lbp)) EXPECT_THROW(CascadeDetector{lbp}, sasl::Error) << lbp;
}

// ---------------------------------------------------------------------------------------------
// GPU

TEST_F(CudaFaceGpu, CandidatesEqualTheHostPortInOrder) {
  CascadeDetector det(alt2());
  const std::vector<Frame> frames = test_frames(10, 8);
  int runs = 0, identical = 0;
  for (const Frame& f : frames)
    for (const Settings& s : settings_for(f.grey.size())) {
      const auto host = det.candidates_host(f.grey, s.scale, s.min_size, s.max_size);
      const auto gpu = det.candidates(f.grey, s.scale, s.min_size, s.max_size);
      ++runs;
      if (host == gpu) ++identical;  // same hits, same (scale, y, x) order
      else ADD_FAILURE() << f.name << " scale " << s.scale << " min " << s.min_size << " max " << s.max_size
                         << ": host port " << host.size() << " hits, GPU " << gpu.size();
    }
  std::printf("[gpu] raw hits identical to the host port on %d of %d runs (%d clip frames)\n", identical, runs,
              clip_frame_count(frames));
}

TEST_F(CudaFaceGpu, FacesEqualOpenCVsOnAtLeast99PercentOfFrames) {
  CascadeDetector det(alt2());
  cv::CascadeClassifier cc(alt2());
  const std::vector<Frame> frames = test_frames(4, 40);
  int runs = 0, identical = 0;
  for (const Frame& f : frames)
    for (const Settings& s : settings_for(f.grey.size())) {
      const auto theirs = opencv_faces(cc, f.grey, s, s.min_neighbors);
      const auto gpu = sorted(det.detect(f.grey, s.scale, s.min_neighbors, s.min_size, s.max_size));
      ++runs;
      if (theirs == gpu) ++identical;
      else std::printf("[gpu] differs: %s scale %.2f: OpenCV %zu faces, GPU %zu\n", f.name.c_str(), s.scale,
                       theirs.size(), gpu.size());
    }
  std::printf("[gpu] faces identical to OpenCV on %d of %d runs (%d clip frames)\n", identical, runs,
              clip_frame_count(frames));
  EXPECT_GE(identical, 0.99 * runs);
}

TEST_F(CudaFaceGpu, ImageSizesChangeBetweenCalls) {
  // Buffers grow and shrink and the feature offsets follow the row stride.
  CascadeDetector det(alt2());
  const std::vector<Frame> frames = test_frames(50, 1);
  for (int round = 0; round < 2; ++round)
    for (const Frame& f : frames) {
      EXPECT_EQ(det.candidates_host(f.grey, 1.1, {}, {}), det.candidates(f.grey, 1.1, {}, {})) << f.name;
      EXPECT_EQ(det.detect_host(f.grey, 1.2, 3, {24, 24}, {}), det.detect(f.grey, 1.2, 3, {24, 24}, {})) << f.name;
    }
  cv::Mat tiny(15, 15, CV_8U, cv::Scalar(0));
  EXPECT_TRUE(det.detect(tiny, 1.1, 3, {}, {}).empty());
  EXPECT_TRUE(det.detect(cv::Mat(100, 120, CV_8U, cv::Scalar(77)), 1.1, 0, {}, {}).empty());  // flat: no variance
}

TEST_F(CudaFaceGpu, DeviceImageGivesTheSameFaces) {
#ifdef SASL_TEST_HAVE_CUDART
  CascadeDetector det(alt2());
  for (const Frame& f : test_frames(25, 2)) {
    uint8_t* d = nullptr;
    size_t pitch = 0;
    ASSERT_EQ(cudaMallocPitch(reinterpret_cast<void**>(&d), &pitch, f.grey.cols, f.grey.rows), cudaSuccess);
    ASSERT_EQ(cudaMemcpy2D(d, pitch, f.grey.data, f.grey.step, f.grey.cols, f.grey.rows, cudaMemcpyHostToDevice),
              cudaSuccess);
    const auto from_device = det.detect_device(d, f.grey.cols, f.grey.rows, pitch, 1.1, 3, {}, {});
    cudaFree(d);
    EXPECT_EQ(det.detect(f.grey, 1.1, 3, {}, {}), from_device) << f.name;
  }
#else
  GTEST_SKIP() << "cuda_runtime.h not on the test's include path";
#endif
}

TEST_F(CudaFaceGpu, FindsTheAstronaut) {
  const cv::Mat grey = astronaut_grey();
  if (grey.empty()) GTEST_SKIP() << "astronaut.png not found";
  CascadeDetector det(alt2());
  const auto faces = det.detect(grey, 1.1, 3, {30, 30}, {});
  ASSERT_FALSE(faces.empty());
  // The astronaut's face is in the upper middle of the 512x512 photo.
  const cv::Rect f = *std::max_element(faces.begin(), faces.end(),
                                       [](const cv::Rect& a, const cv::Rect& b) { return a.area() < b.area(); });
  EXPECT_GT(f.x + f.width / 2, 150);
  EXPECT_LT(f.x + f.width / 2, 300);
  EXPECT_LT(f.y + f.height / 2, 200);
}

#endif  // SASL_HAVE_CUDA
