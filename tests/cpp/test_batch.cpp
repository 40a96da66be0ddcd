// The batch of many videos (sasl/batch.hpp): workers share the videos out and the results
// come back in input order, equal to analysing each video on its own; a bad video is reported in
// its turn and the others go on. On a GPU host: two workers on one GPU against one.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sasl/batch.hpp"
#include "sasl/error.hpp"
#include "test_paths.hpp"

namespace fs = std::filesystem;
using namespace sasl;

namespace {

// A small .y4m (read without videoio, so this runs on a GPU host without it too): the astronaut's
// face where the photo is found (a grey oval otherwise), and a skin-coloured block moving like a hand.
std::string write_clip(const fs::path& dir, const std::string& name, int frames, int seed) {
  const cv::Size size(320, 240);
  cv::Mat head;
  std::string photo = SASL_ASTRONAUT_PNG;
  // A GPU host without Debian's OpenCV carries copies in $SASL_CUDA_CLIPS, and its stand-in
  // imgcodecs reads the PPM one (tools/gpu-host/make_data.sh writes both).
  const std::string carried = sasl_test::carried_dir();
  if ((photo.empty() || !fs::exists(photo)) && !carried.empty()) photo = carried + "/astronaut.png";
  if (!fs::exists(photo) && !carried.empty()) photo = carried + "/astronaut.ppm";
  if (fs::exists(photo)) {
    const cv::Mat p = cv::imread(photo);
    if (!p.empty()) cv::resize(p(cv::Rect(140, 20, 180, 180)), head, {100, 100}, 0, 0, cv::INTER_AREA);
  }
  const fs::path path = dir / (name + ".y4m");
  std::ofstream out(path, std::ios::binary);
  out << "YUV4MPEG2 W" << size.width << " H" << size.height << " F15:1 Ip A1:1 C420jpeg\n";
  for (int f = 0; f < frames; ++f) {
    cv::Mat bgr(size, CV_8UC3, cv::Scalar(70 + seed * 10, 90, 100));
    if (!head.empty()) head.copyTo(bgr(cv::Rect(110 + (f % 4), 20, 100, 100)));
    else cv::ellipse(bgr, {160, 70}, {40, 50}, 0, 0, 360, cv::Scalar(150, 170, 200), -1);
    const int x = 40 + (f * (7 + seed)) % 200, y = 130 + (f * 5) % 80;
    cv::rectangle(bgr, cv::Rect(x, y, 40, 35), cv::Scalar(120, 150, 210), -1);
    cv::Mat yuv;
    cv::cvtColor(bgr, yuv, cv::COLOR_BGR2YUV_I420);
    out << "FRAME\n";
    out.write(reinterpret_cast<const char*>(yuv.data), static_cast<std::streamsize>(yuv.total()));
  }
  return path.string();
}

struct Clips {
  fs::path dir;
  std::vector<std::string> videos;  // good, good, bad, good
  Clips() {
    dir = fs::temp_directory_path() / ("sasl_batch_" + std::to_string(getpid()));
    fs::create_directories(dir);
    videos.push_back(write_clip(dir, "a", 24, 1));
    videos.push_back(write_clip(dir, "b", 31, 2));
    const fs::path bad = dir / "not_a_video.y4m";
    std::ofstream(bad) << "this is not a video\n";
    videos.push_back(bad.string());
    videos.push_back(write_clip(dir, "c", 17, 3));
  }
  ~Clips() {
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

bool same(const AnalysisResult& a, const AnalysisResult& b, std::string& why) {
  if (a.frames.size() != b.frames.size()) return why = "frame counts differ", false;
  for (size_t i = 0; i < a.frames.size(); ++i) {
    const FramePrediction &x = a.frames[i], &y = b.frames[i];
    if (x.features.face_found != y.features.face_found || x.features.face != y.features.face ||
        x.features.processed != y.features.processed || x.cells.right_cell != y.cells.right_cell ||
        x.cells.left_cell != y.cells.left_cell || x.cells.right_conf != y.cells.right_conf ||
        x.cells.left_conf != y.cells.left_conf)
      return why = "frame " + std::to_string(i) + " differs", false;
  }
  return true;
}

void check_batch(const std::vector<std::string>& workers, const std::string& reference_backend) {
  const std::string model_path = sasl_test::source_dir() + "/models/default.saslmodel";
  if (!fs::exists(model_path)) GTEST_SKIP() << model_path << " not found";
  const WristModel model = WristModel::load(model_path);
  ExtractionParams params = model.extraction;
  if (params.cascade.empty()) params.cascade = sasl_test::default_cascade();  // a copy where none is installed
  const Clips clips;
  AnalysisOptions o;
  o.backend = reference_backend;
  std::vector<AnalysisResult> alone(clips.videos.size());
  for (size_t i = 0; i < clips.videos.size(); ++i)
    if (i != 2) alone[i] = analyse_video(clips.videos[i], params, &model, o);

  std::vector<int> order;
  std::vector<std::string> used;
  int processed = 0, faces = 0;
  int progress_calls = 0;
  o.progress = [&](int done, int total) {
    EXPECT_EQ(total, 4);
    EXPECT_EQ(done, ++progress_calls);
    return true;
  };
  analyse_batch(clips.videos, params, &model, workers, o, [&](BatchVideoResult& r) {
    order.push_back(r.index);
    used.push_back(r.worker);
    EXPECT_EQ(r.video, clips.videos[static_cast<size_t>(r.index)]);
    if (r.index == 2) {
      EXPECT_FALSE(r.ok);
      EXPECT_NE(r.error.find("not_a_video"), std::string::npos) << r.error;
      EXPECT_EQ(r.error.find('\n'), std::string::npos);
    } else {
      EXPECT_TRUE(r.ok) << r.error;
      std::string why;
      EXPECT_TRUE(same(r.result, alone[static_cast<size_t>(r.index)], why)) << r.video << ": " << why;
      processed += r.result.processed();
      faces += r.result.faces_found();
    }
    return true;
  });
  EXPECT_EQ(order, (std::vector<int>{0, 1, 2, 3}));
  EXPECT_EQ(progress_calls, 4);
  EXPECT_GT(processed, 10);  // the clips are signed, so the comparison covers predictions
  EXPECT_GT(faces, 60);
  std::printf("[batch] %zu workers (%s...): 4 videos in input order, 3 equal to one-by-one analysis (%d frames with a "
              "face, %d processed), the bad one reported\n",
              workers.size(), workers[0].c_str(), faces, processed);
}

bool gpu_available() { return cuda_built() && !cuda_devices().empty(); }

}  // namespace

TEST(Batch, WorkersOnTheCpuGiveEachVideosOwnResultInInputOrder) { check_batch({"cpu", "cpu"}, "cpu"); }

TEST(Batch, StopsWhenTheCallerSaysSo) {
  const std::string model_path = sasl_test::source_dir() + "/models/default.saslmodel";
  if (!fs::exists(model_path)) GTEST_SKIP() << model_path << " not found";
  const WristModel model = WristModel::load(model_path);
  const Clips clips;
  int seen = 0;
  analyse_batch(clips.videos, model.extraction, &model, {"cpu"}, {}, [&](BatchVideoResult&) { return ++seen < 2; });
  EXPECT_EQ(seen, 2);
  EXPECT_THROW(analyse_batch(clips.videos, model.extraction, &model, {}, {}, [](BatchVideoResult&) { return true; }),
               Error);
}

TEST(Batch, DeviceListsAreCheckedAndTurnedIntoWorkers) {
  EXPECT_EQ(batch_workers("cpu", 3), (std::vector<std::string>{"cpu", "cpu", "cpu"}));
  EXPECT_THROW(batch_workers("cpu", 0), Error);
  EXPECT_THROW(batch_workers("0,x", 1), Error);
  EXPECT_THROW(batch_workers("0,0", 1), Error);  // twice: --jobs is the way
  if (!gpu_available()) {
    try {
      batch_workers("all", 1);
      ADD_FAILURE() << "no GPU here, yet --devices all was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("no CUDA device"), std::string::npos) << e.what();
    }
    return;
  }
  const int n = static_cast<int>(cuda_devices().size());
  const std::vector<std::string> all = batch_workers("all", 2);
  EXPECT_EQ(static_cast<int>(all.size()), 2 * n);
  EXPECT_EQ(all[0], "cuda:" + std::to_string(cuda_devices()[0].index));
  EXPECT_THROW(batch_workers("999", 1), Error);   // no such device
}

TEST(BatchCuda, TwoWorkersOnOneGpuGiveOneWorkersResults) {
  if (!gpu_available()) GTEST_SKIP() << "no CUDA device (or a build without CUDA): CUDA tests skipped";
  check_batch({"cuda:0", "cuda:0"}, "cuda:0");
}
