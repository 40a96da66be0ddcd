// The CUDA backend against the CPU backend (the reference), frame by frame: every stage mask
// (StageImages), the counts, the 40x30 features, the face boxes and the processed flags, for every
// preset, on the real clips and on generated ones, in latency mode (process) and throughput mode
// (process_batch), with and without CUDA graphs. Each clip/preset prints one summary line:
//
//   [cuda-vs-cpu] CLIP PRESET RUN: N frames, faces equal a/N, processed equal b/N, ...
//
// followed, where frames differ, by one line for each of the first ten of them (processed, motion
// and cleaned pixel counts, CPU and GPU; which masks differ).
//
// Where the installed face cascade is missing, the copy in $SASL_CUDA_CLIPS is used.
//
// Without a CUDA device (or in a build without CUDA) the GPU tests skip; CudaBackend.* checks the
// backend is refused with a clear message then.
//
// Clips: {real,procedural}_*.y4m[.gz] in $SASL_CUDA_CLIPS (tools/gpu-host/make_data.sh writes
// them, for a GPU host without videoio, where the real .mp4 clips travel as .y4m); the real clips
// (sasl_test::real_dir()) where OpenCV can read them and no .y4m of the same clip was found; and
// synthetic clips made here from the astronaut photograph (SASL_ASTRONAUT_PNG, or astronaut.png in
// $SASL_CUDA_CLIPS).
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <random>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "sasl/error.hpp"
#include "sasl/extract.hpp"
#include "sasl/params.hpp"
#include "sasl/stages.hpp"
#include "sasl/video.hpp"
#include "clips.hpp"
#include "test_paths.hpp"

#ifdef SASL_HAVE_CUDA
#include "sasl/cuda_backend.hpp"
#endif
#include "sasl/detail/pixel_ops.hpp"  // px::block_mean: the area kernel's arithmetic, for the mismatch report

using namespace sasl;
namespace fs = std::filesystem;
using sasl_test::clip_name;
using sasl_test::read_clip;

namespace {

bool gpu_available() { return cuda_built() && !cuda_devices().empty(); }

#define SKIP_WITHOUT_GPU() \
  if (!gpu_available()) GTEST_SKIP() << "no CUDA device (or a build without CUDA): CUDA tests skipped"

// ---------------------------------------------------------------------------------------------
// Clips

struct Clip {
  std::string name;
  std::vector<cv::Mat> frames;
};

// The default cascade where Debian installs it, else the copy in $SASL_CUDA_CLIPS (a GPU host
// without opencv-data; test_paths.hpp).
std::string cascade_file() { return sasl_test::default_cascade(); }

ExtractionParams with_cascade(ExtractionParams p) {
  if (p.cascade.empty()) p.cascade = cascade_file();
  return p;
}

cv::Mat astronaut() {
  cv::Mat img = cv::imread(SASL_ASTRONAUT_PNG);
  for (const auto& d : sasl_test::carried_dirs()) {
    if (!img.empty()) break;
    img = cv::imread((d / "astronaut.png").string());
  }
  return img;
}

// A synthetic signer: textured wall, dark torso, the astronaut's face, two skin-coloured hands
// (the face's nose colour) moving fast enough for the motion gate, a little sensor noise.
Clip synthetic_clip(const cv::Mat& face_photo, cv::Size size, int frames, unsigned seed) {
  Clip c;
  c.name = "synthetic_" + std::to_string(size.width) + "x" + std::to_string(size.height);
  std::mt19937 rng(seed);
  cv::Mat wall(size, CV_8UC3);
  cv::randu(wall, cv::Scalar(120, 130, 140), cv::Scalar(170, 175, 185));
  cv::GaussianBlur(wall, wall, {0, 0}, 2.0);
  const int side = static_cast<int>(0.3 * size.height);
  cv::Mat face;
  cv::resize(face_photo(cv::Rect(150, 30, 200, 200)), face, {side, side}, 0, 0, cv::INTER_AREA);
  const cv::Rect face_box(size.width / 2 - side / 2, static_cast<int>(0.08 * size.height), side, side);
  const cv::Scalar skin = cv::mean(face(cv::Rect(side * 2 / 5, side / 2, side / 5, side / 6)));
  for (int f = 0; f < frames; ++f) {
    cv::Mat img = wall.clone();
    cv::rectangle(img, cv::Rect(size.width / 4, face_box.y + side, size.width / 2, size.height), {40, 35, 30},
                  cv::FILLED);
    face.copyTo(img(face_box));
    const double t = f + 0.3 * seed;
    for (int hand = 0; hand < 2; ++hand) {
      const double sx = hand ? 0.72 : 0.28;
      const cv::Point centre(static_cast<int>(size.width * (sx + 0.12 * std::sin(t * 0.9 + hand))),
                             static_cast<int>(size.height * (0.7 + 0.15 * std::cos(t * 0.7 + 2 * hand))));
      cv::ellipse(img, centre, {size.height / 12, size.height / 9}, 20.0 * hand, 0, 360, skin, cv::FILLED);
      cv::line(img, centre, {hand ? size.width * 3 / 4 : size.width / 4, face_box.y + side + size.height / 10}, skin,
               std::max(2, size.height / 24));
    }
    cv::Mat noise(size, CV_16SC3);
    cv::randn(noise, 0, 2);
    cv::Mat out;
    img.convertTo(out, CV_16SC3);
    out += noise;
    out.convertTo(img, CV_8UC3);
    c.frames.push_back(img);
  }
  (void)rng;
  return c;
}

// ---------------------------------------------------------------------------------------------
// Comparison

const char* const kMaskNames[] = {"skin", "motion", "moving_skin", "cleaned", "features"};

// One frame's values in a mode and on the CPU (listed by the report where they differ).
struct FrameDiff {
  int frame = 0;
  bool stages = false;  // the mode asked for this frame's stage images
  bool face_equal = true;
  bool processed_cpu = false, processed_gpu = false;
  int motion_cpu = 0, motion_gpu = 0, cleaned_cpu = 0, cleaned_gpu = 0;
  int feature_diff = 0;  // max |difference| of the features; -1: present on one side only
  long long mask_px[5] = {};
};

constexpr int kListedFrames = 10;  // differing frames listed per clip / preset / mode

struct Tally {
  int frames = 0, faces = 0, processed = 0, motion_px = 0, cleaned_px = 0, feature_presence = 0;
  int max_feature_diff = 0;
  int stage_frames = 0;
  long long mask_px[5] = {};
  int first_bad_frame = -1;
  std::map<int, FrameDiff> rows;  // every frame's values, CPU and GPU
  std::set<int> differing;        // the frames that differ (the report lists the first few)

  void bad(int frame) {
    if (first_bad_frame < 0) first_bad_frame = frame;
  }
  void add(const FrameFeatures& ref, const FrameFeatures& got, bool stages = false) {
    ++frames;
    const bool face = ref.face_found == got.face_found && ref.face == got.face && ref.face_used == got.face_used;
    faces += face;
    processed += ref.processed == got.processed;
    motion_px += ref.motion_pixels == got.motion_pixels;
    cleaned_px += ref.cleaned_pixels == got.cleaned_pixels;
    int feature_diff = 0;
    if (ref.features.empty() != got.features.empty()) {
      ++feature_presence;
      feature_diff = -1;
    } else if (!ref.features.empty()) {
      feature_diff = static_cast<int>(cv::norm(ref.features, got.features, cv::NORM_INF));
      max_feature_diff = std::max(max_feature_diff, feature_diff);
    }
    FrameDiff& d = rows[ref.frame];
    d.frame = ref.frame;
    d.stages = stages;
    d.face_equal = face;
    d.processed_cpu = ref.processed, d.processed_gpu = got.processed;
    d.motion_cpu = ref.motion_pixels, d.motion_gpu = got.motion_pixels;
    d.cleaned_cpu = ref.cleaned_pixels, d.cleaned_gpu = got.cleaned_pixels;
    d.feature_diff = feature_diff;
    if (!face || ref.processed != got.processed || ref.motion_pixels != got.motion_pixels ||
        ref.cleaned_pixels != got.cleaned_pixels || feature_diff != 0) {
      bad(ref.frame);
      differing.insert(ref.frame);
    }
  }
  static long long mismatch(const cv::Mat& a, const cv::Mat& b) {
    if (a.empty() && b.empty()) return 0;
    if (a.empty() != b.empty() || a.size() != b.size() || a.type() != b.type())
      return static_cast<long long>(std::max(a.total(), b.total()));
    cv::Mat d;
    cv::compare(a, b, d, cv::CMP_NE);
    return cv::countNonZero(d.reshape(1));
  }
  void add_stages(int frame, const StageImages& ref, const StageImages& got) {
    ++stage_frames;
    const cv::Mat* r[] = {&ref.skin, &ref.motion, &ref.moving_skin, &ref.cleaned, &ref.features};
    const cv::Mat* g[] = {&got.skin, &got.motion, &got.moving_skin, &got.cleaned, &got.features};
    for (int i = 0; i < 5; ++i) {
      const long long m = mismatch(*r[i], *g[i]);
      mask_px[i] += m;
      if (m) {
        bad(frame);
        differing.insert(frame);
        FrameDiff& d = rows[frame];  // add() has filled in the frame's counts
        d.frame = frame;
        d.stages = true;
        d.mask_px[i] = m;
      }
    }
  }
  void report(const std::string& clip, const std::string& preset, const std::string& run) const {
    std::printf("[cuda-vs-cpu] %s %s %s: %d frames, faces equal %d/%d, processed equal %d/%d, motion px equal %d/%d, "
                "cleaned px equal %d/%d, features present/absent differ %d, max feature diff %d",
                clip.c_str(), preset.c_str(), run.c_str(), frames, faces, frames, processed, frames, motion_px, frames,
                cleaned_px, frames, feature_presence, max_feature_diff);
    if (stage_frames) {
      std::printf(", mask mismatches on %d stage frames:", stage_frames);
      for (int i = 0; i < 5; ++i) std::printf(" %s %lld", kMaskNames[i], mask_px[i]);
    }
    if (first_bad_frame >= 0) std::printf(", first differing frame %d", first_bad_frame);
    std::printf("\n");
    // Per differing frame (first few): processed, motion and cleaned pixel counts, CPU / GPU.
    int listed = 0;
    for (const int frame : differing) {
      if (listed++ == kListedFrames) {
        std::printf("[cuda-vs-cpu]   ... %zu differing frames in all\n", differing.size());
        break;
      }
      const auto it = rows.find(frame);
      const FrameDiff d = it != rows.end() ? it->second : FrameDiff{};
      std::printf("[cuda-vs-cpu]   frame %d%s: processed cpu %d gpu %d, motion px cpu %d gpu %d, cleaned px cpu %d gpu %d",
                  frame, d.stages ? " (stage images)" : "", d.processed_cpu, d.processed_gpu, d.motion_cpu, d.motion_gpu,
                  d.cleaned_cpu, d.cleaned_gpu);
      if (!d.face_equal) std::printf(", faces differ");
      if (d.feature_diff < 0) std::printf(", features present on one side only");
      else if (d.feature_diff > 0) std::printf(", features differ by up to %d", d.feature_diff);
      for (int i = 0; i < 5; ++i)
        if (d.mask_px[i]) std::printf(", %s mask %lld px", kMaskNames[i], d.mask_px[i]);
      std::printf("\n");
    }
    std::fflush(stdout);
  }
  void expect_ok(const std::string& what) const {
    EXPECT_GE(faces, static_cast<int>(std::ceil(0.99 * frames))) << what;
    EXPECT_EQ(processed, frames) << what;
    EXPECT_EQ(motion_px, frames) << what;
    EXPECT_EQ(cleaned_px, frames) << what;
    EXPECT_EQ(feature_presence, 0) << what;
    EXPECT_LE(max_feature_diff, 1) << what;
    for (int i = 0; i < 5; ++i) EXPECT_EQ(mask_px[i], 0) << what << ": " << kMaskNames[i] << " mask";
  }
};

#ifdef SASL_HAVE_CUDA

bool g_gpu_faces = false;  // the GPU cascade instead of the host one (CudaEquivalence.GpuFaceDetector)

std::unique_ptr<Extractor> cuda_extractor(const ExtractionParams& p, bool graphs, int slots) {
  CudaOptions o;
  o.use_graphs = graphs;
  o.slots = slots;
  o.gpu_faces = g_gpu_faces;
  return make_cuda_backend(o)->make_extractor(p);
}

// One clip, one parameter set: the CPU once (with stage images on every frame: the reference for
// every mode, see CudaEquivalence.CpuResultsDoNotDependOnStageImages), the CUDA backend in several
// modes beside it.
//   latency+stages   process(frame, &stages) on every frame (graphs): every mask compared
//   batch8           process_batch, 8 frames in flight, graphs, no stage images
//   batch3-nograph   process_batch, 3 in flight, launches without graphs, stage images on every 5th frame
//   latency          process(frame) without stage images (graphs); only with `all_modes`
void compare_clip(const Clip& clip, const ExtractionParams& params, const std::string& label, bool all_modes) {
  const ExtractionParams p = with_cascade(params);
  auto cpu = make_backend("cpu")->make_extractor(p);
  auto latency_stages = cuda_extractor(p, true, 8);
  auto batch8 = cuda_extractor(p, true, 8);
  auto batch3 = cuda_extractor(p, false, 3);
  std::unique_ptr<Extractor> latency = all_modes ? cuda_extractor(p, true, 1) : nullptr;

  Tally t_stages, t_batch8, t_batch3, t_latency;
  std::vector<FrameFeatures> reference;
  std::map<int, StageImages> reference_stages;  // frames whose stages batch3 also asks for
  std::vector<cv::Mat> pending8, pending3;
  double cpu_s = 0, batch8_s = 0;
  using clock = std::chrono::steady_clock;

  auto run_batch8 = [&] {
    if (pending8.empty()) return;
    const auto t0 = clock::now();
    const auto got = batch8->process_batch(pending8);
    batch8_s += std::chrono::duration<double>(clock::now() - t0).count();
    const size_t first = reference.size() - pending8.size();
    for (size_t i = 0; i < got.size(); ++i) t_batch8.add(reference[first + i], got[i]);
    pending8.clear();
  };
  auto run_batch3 = [&] {
    if (pending3.empty()) return;
    const size_t first = reference.size() - pending3.size();
    std::vector<StageImages> st(pending3.size());
    std::vector<StageImages*> want(pending3.size(), nullptr);
    for (size_t i = 0; i < pending3.size(); ++i)
      if ((first + i) % 5 == 0) want[i] = &st[i];
    const auto got = batch3->process_batch(pending3, want);
    for (size_t i = 0; i < got.size(); ++i) {
      t_batch3.add(reference[first + i], got[i], want[i] != nullptr);
      if (want[i]) {
        t_batch3.add_stages(static_cast<int>(first + i), reference_stages.at(static_cast<int>(first + i)), st[i]);
        reference_stages.erase(static_cast<int>(first + i));
      }
    }
    pending3.clear();
  };

  for (size_t i = 0; i < clip.frames.size(); ++i) {
    const cv::Mat& frame = clip.frames[i];
    StageImages st_cpu, st_gpu;
    auto t0 = clock::now();
    const FrameFeatures ref = cpu->process(frame, &st_cpu);
    cpu_s += std::chrono::duration<double>(clock::now() - t0).count();
    reference.push_back(ref);
    if (i % 5 == 0) reference_stages[static_cast<int>(i)] = st_cpu;

    const FrameFeatures got = latency_stages->process(frame, &st_gpu);
    t_stages.add(ref, got, true);
    t_stages.add_stages(static_cast<int>(i), st_cpu, st_gpu);
    if (latency) t_latency.add(ref, latency->process(frame));

    pending8.push_back(frame);
    if (pending8.size() == 8) run_batch8();
    pending3.push_back(frame);
    if (pending3.size() == 3) run_batch3();
  }
  run_batch8();
  run_batch3();

  const std::string& preset = label;
  const std::string preset_run = g_gpu_faces ? preset + " gpu-faces" : preset;
  t_stages.report(clip.name, preset_run, "latency+stages");
  t_batch8.report(clip.name, preset_run, "batch8");
  t_batch3.report(clip.name, preset_run, "batch3-nograph");
  if (latency) t_latency.report(clip.name, preset_run, "latency");
  std::printf("[cuda-vs-cpu] %s %s timing: CPU %.2f s (with stage images), CUDA batch8 %.2f s (both include host face detection)\n",
              clip.name.c_str(), preset.c_str(), cpu_s, batch8_s);
  const std::string what = clip.name + " " + preset;
  if (g_gpu_faces) {
    // Another detector: the bar is the face boxes on >= 99% of frames; a differing box
    // changes that frame's masks, so the rest is reported, not required.
    for (const Tally* t : {&t_stages, &t_batch8, &t_batch3})
      EXPECT_GE(t->faces, static_cast<int>(std::ceil(0.99 * t->frames))) << what;
    return;
  }
  t_stages.expect_ok(what + " latency+stages");
  t_batch8.expect_ok(what + " batch8");
  t_batch3.expect_ok(what + " batch3-nograph");
  if (latency) t_latency.expect_ok(what + " latency");
  EXPECT_EQ(t_stages.frames, static_cast<int>(clip.frames.size()));
  EXPECT_EQ(t_batch8.frames, static_cast<int>(clip.frames.size()));
  EXPECT_EQ(t_batch3.frames, static_cast<int>(clip.frames.size()));
}

// A failed area resize, explained: how many output pixels differ, the rows and columns they are in,
// and for the first few the GPU's value, OpenCV's and the kernel's own arithmetic run here on the
// host (px::block_mean, the function the kernel calls). GPU != host: the kernel did not see the
// image it was given (an upload not finished, a wrong offset) or is not this code; host != OpenCV:
// the arithmetic (rounding) is wrong.
std::string area_mismatch(const cv::Mat& img, const cv::Mat& got, const cv::Mat& want, int bx, int by) {
  const float inv_area = 1.f / static_cast<float>(bx * by);
  std::string rows, cols, first;
  std::set<int> bad_rows, bad_cols;
  int bad = 0, host_vs_opencv = 0, gpu_vs_host = 0;
  for (int oy = 0; oy < want.rows; ++oy)
    for (int ox = 0; ox < want.cols; ++ox) {
      const int host = px::block_mean(img.data, img.step, ox, oy, bx, by, inv_area);
      const int g = got.at<uchar>(oy, ox), w = want.at<uchar>(oy, ox);
      host_vs_opencv += host != w;
      gpu_vs_host += g != host;
      if (g == w) continue;
      ++bad;
      bad_rows.insert(oy);
      bad_cols.insert(ox);
      if (bad <= 8) {
        int sum = 0;
        for (int y = 0; y < by; ++y)
          for (int x = 0; x < bx; ++x) sum += img.at<uchar>(oy * by + y, ox * bx + x);
        first += " (" + std::to_string(ox) + "," + std::to_string(oy) + ") gpu " + std::to_string(g) + " opencv " +
                 std::to_string(w) + " host " + std::to_string(host) + " sum " + std::to_string(sum) + ";";
      }
    }
  for (int r : bad_rows) rows += " " + std::to_string(r);
  for (int c : bad_cols) cols += " " + std::to_string(c);
  std::ostringstream o;
  o << img.cols << "x" << img.rows << " -> " << want.cols << "x" << want.rows << " (blocks " << bx << "x" << by
    << "): " << bad << " of " << want.total() << " pixels differ; the kernel's arithmetic on the host differs from "
    << "OpenCV in " << host_vs_opencv << " and the GPU from it in " << gpu_vs_host << "; rows" << rows << "; columns"
    << cols << ";" << first;
  return o.str();
}

void compare_presets(const Clip& clip, bool all_modes) {
  for (const Preset preset : {Preset::Orig, Preset::Mod, Preset::Default})
    compare_clip(clip, ExtractionParams::for_preset(preset), preset_name(preset), all_modes);
}

#endif  // SASL_HAVE_CUDA

}  // namespace

// ---------------------------------------------------------------------------------------------

TEST(CudaBackend, OfferedOnlyWithADeviceElseAClearError) {
  const auto names = available_backends();
  const bool listed = std::find(names.begin(), names.end(), "cuda") != names.end();
  if (!gpu_available()) {
    EXPECT_FALSE(listed);
    try {
      make_backend("cuda");
      FAIL() << "make_backend(\"cuda\") should refuse without a device";
    } catch (const Error& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("cuda"), std::string::npos) << m;
      EXPECT_NE(m.find("--backend cpu"), std::string::npos) << m;
    }
    return;
  }
  EXPECT_TRUE(listed);
  EXPECT_EQ(make_backend("cuda")->name(), "cuda");
  const auto devices = cuda_devices();
  for (const auto& d : devices)
    std::printf("[cuda] device %d: %s, %.1f GiB, compute %d.%d\n", d.index, d.name.c_str(), d.memory_bytes / 1073741824.0,
                d.compute_major, d.compute_minor);
}

// compare_clip's CPU reference has stage images on every frame, while the batch modes ask for them on
// no frame or some: a fair comparison only because a frame's results do not depend on whether its
// stage images were asked for (a frame that is not processed runs the mask stages for its images
// only, and its cleaned_pixels stays 0). Until that rule, the CPU gave such frames (motion below the
// gate, the default preset's dilated motion) their cleaned count with stage images and 0 without,
// and the batch modes "differed" on exactly those frames. Needs no GPU.
TEST(CudaEquivalence, CpuResultsDoNotDependOnStageImages) {
  Clip clip;
  for (const auto& f : sasl_test::carried_clips("real_"))
    if (clip_name(f) == "real_asl_soup_320x240") {
      clip.name = clip_name(f);
      clip.frames = read_clip(f);
    }
  const std::string mp4 = sasl_test::real_clip("asl_soup_320x240.mp4");
  if (clip.frames.empty() && !mp4.empty()) {
    try {
      clip.name = "asl_soup_320x240";
      clip.frames = read_clip(mp4);
    } catch (const Error&) {
      clip.frames.clear();  // no videoio here
    }
  }
  if (clip.frames.empty()) {
    const cv::Mat photo = astronaut();
    if (photo.empty()) GTEST_SKIP() << "neither the asl_soup clip nor astronaut.png found";
    clip = synthetic_clip(photo, {320, 240}, 30, 3);
  }
  for (const Preset preset : {Preset::Default, Preset::Mod, Preset::Orig}) {
    const ExtractionParams p = with_cascade(ExtractionParams::for_preset(preset));
    auto with_stages = make_backend("cpu")->make_extractor(p);
    auto without = make_backend("cpu")->make_extractor(p);
    std::vector<FrameFeatures> all, none;
    for (const cv::Mat& frame : clip.frames) {
      StageImages st;
      all.push_back(with_stages->process(frame, &st));
      none.push_back(without->process(frame));
    }
    // process_batch with stage images on every third frame, and without any.
    std::vector<StageImages> st(clip.frames.size());
    std::vector<StageImages*> some(clip.frames.size(), nullptr);
    for (size_t i = 0; i < some.size(); i += 3) some[i] = &st[i];
    const auto batch_some = make_backend("cpu")->make_extractor(p)->process_batch(clip.frames, some);
    const auto batch_none = make_backend("cpu")->make_extractor(p)->process_batch(clip.frames);
    ASSERT_EQ(batch_some.size(), clip.frames.size());
    ASSERT_EQ(batch_none.size(), clip.frames.size());
    int processed = 0, unprocessed_with_motion = 0;
    Tally t_all, t_some, t_batch;  // "gpu" in their lines is the run named, "cpu" the one without stage images
    for (size_t i = 0; i < clip.frames.size(); ++i) {
      const FrameFeatures& want = none[i];
      processed += want.processed;
      unprocessed_with_motion += !want.processed && want.motion_pixels > 0;
      t_all.add(want, all[i], true);
      t_some.add(want, batch_some[i], some[i] != nullptr);
      t_batch.add(want, batch_none[i]);
      if (!want.processed) EXPECT_EQ(want.cleaned_pixels, 0) << clip.name << " frame " << i;
    }
    std::printf("[cuda-vs-cpu] %s %s: CPU with and without stage images, %zu frames, %d processed, %d not processed "
                "with motion\n",
                clip.name.c_str(), preset_name(preset), clip.frames.size(), processed, unprocessed_with_motion);
    const std::string what = clip.name + " " + preset_name(preset);
    for (const auto& [t, run] : {std::pair<const Tally*, const char*>{&t_all, "cpu process+stages"},
                                 {&t_some, "cpu batch+stages/3"},
                                 {&t_batch, "cpu batch"}}) {
      t->report(clip.name, preset_name(preset), run);
      t->expect_ok(what + " " + run);
      EXPECT_EQ(t->max_feature_diff, 0) << what << " " << run;
      EXPECT_TRUE(t->differing.empty()) << what << " " << run;
    }
  }
}

#ifdef SASL_HAVE_CUDA

TEST(CudaKernels, ColourConversionMatchesOpenCvOnEveryColour) {
  SKIP_WITHOUT_GPU();
  cv::Mat img(4096, 4096, CV_8UC3);
  for (int y = 0; y < 4096; ++y)
    for (int x = 0; x < 4096; ++x) {
      const int c = y * 4096 + x;
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(c & 255, (c >> 8) & 255, c >> 16);
    }
  cv::Mat grey, hsv, want_grey, want_hsv;
  cuda_kernels::colour(img, grey, hsv);
  cv::cvtColor(img, want_grey, cv::COLOR_BGR2GRAY);
  cv::cvtColor(img, want_hsv, cv::COLOR_BGR2HSV);
  EXPECT_EQ(cv::countNonZero(grey != want_grey), 0);
  cv::Mat d;
  cv::compare(hsv.reshape(1), want_hsv.reshape(1), d, cv::CMP_NE);
  EXPECT_EQ(cv::countNonZero(d), 0);
}

TEST(CudaKernels, MorphologyMatchesOpenCv) {
  SKIP_WITHOUT_GPU();
  std::mt19937 rng(3);
  for (int trial = 0; trial < 40; ++trial) {
    const cv::Size size(1 + static_cast<int>(rng() % 700), 1 + static_cast<int>(rng() % 500));
    const int e = 1 + 2 * static_cast<int>(rng() % 25), d = 1 + 2 * static_cast<int>(rng() % 25);
    cv::Mat m(size, CV_8U);
    cv::randu(m, 0, 256);
    if (trial % 2) cv::threshold(m, m, 60, 255, cv::THRESH_BINARY);
    const cv::Mat got = cuda_kernels::erode_dilate(m, e, d);
    cv::Mat want;
    cv::erode(m, want, cv::getStructuringElement(cv::MORPH_RECT, {e, e}));
    cv::dilate(want, want, cv::getStructuringElement(cv::MORPH_RECT, {d, d}));
    ASSERT_EQ(cv::countNonZero(got != want), 0) << size << " erode " << e << " dilate " << d;
  }
  // Tall frames and big elements (the column pass's shared memory).
  cv::Mat tall(1080, 1920, CV_8U);
  cv::randu(tall, 0, 256);
  cv::threshold(tall, tall, 40, 255, cv::THRESH_BINARY);
  const cv::Mat got = cuda_kernels::erode_dilate(tall, 61, 41);
  cv::Mat want;
  cv::erode(tall, want, cv::getStructuringElement(cv::MORPH_RECT, {61, 61}));
  cv::dilate(want, want, cv::getStructuringElement(cv::MORPH_RECT, {41, 41}));
  EXPECT_EQ(cv::countNonZero(got != want), 0);
}

// Every integer block the backend resizes on the GPU (all but 2x2, which OpenCV rounds in its own
// SIMD code and the backend leaves to the host), on random and on binary images, against
// cv::resize(INTER_AREA); on a mismatch, area_mismatch() says where and what each side computed.
TEST(CudaKernels, AreaResizeMatchesOpenCv) {
  SKIP_WITHOUT_GPU();
  struct Case {
    cv::Size src;
    int w, h;
  };
  // The frame sizes first (random and binary images each), then a sweep of block shapes (one image
  // each, random or binary in turn; the host reference checks every shape up to 32x32 against OpenCV,
  // this checks the kernel computes what the host reference does). Few enough launches for the
  // compute-sanitizer runs, which include this test.
  const size_t named = 9;
  std::vector<Case> cases = {{{640, 480}, 40, 30},  {{320, 240}, 40, 30},   {{640, 360}, 40, 30},
                             {{1280, 720}, 40, 30}, {{360, 270}, 40, 30},   {{1920, 1080}, 40, 30},
                             {{3840, 2160}, 40, 30}, {{1280, 720}, 64, 48}, {{1288, 720}, 7, 5}};
  for (int bx = 1; bx <= 24; ++bx)
    for (const int by : {1, 2, 3, 4, 5, 7, 9, 12, 16, 24})
      if (bx != 2 || by != 2) cases.push_back({{40 * bx, 30 * by}, 40, 30});
  for (int b = 25; b <= 64; b += 13) cases.push_back({{13 * b, 11 * (b + 1)}, 13, 11});
  std::mt19937 rng(11);
  int failures = 0;
  for (size_t ci = 0; ci < cases.size(); ++ci) {
    const Case& c = cases[ci];
    int bx = 0, by = 0;
    ASSERT_TRUE(stages::area_resize_is_block_mean(c.src, c.w, c.h, bx, by)) << c.src << " -> " << c.w << "x" << c.h;
    const std::vector<int> kinds = ci < named ? std::vector<int>{0, 1} : std::vector<int>{static_cast<int>(ci % 2)};
    for (const int binary : kinds) {
      cv::Mat img(c.src, CV_8U);
      cv::randu(img, 0, 256);
      if (binary) cv::threshold(img, img, static_cast<double>(rng() % 256), 255, cv::THRESH_BINARY);
      const cv::Mat got = cuda_kernels::area_resize(img, c.w, c.h);
      const cv::Mat want = stages::area_resize(img, c.w, c.h);
      const int bad = cv::countNonZero(got != want);
      if (bad && failures++ < 5) ADD_FAILURE() << area_mismatch(img, got, want, bx, by);
      EXPECT_EQ(bad, 0) << c.src << " -> " << c.w << "x" << c.h << (binary ? " binary" : " random");
    }
  }
}

// The general area path on the device (the grid's region around the face, any size): the kernel
// against cv::resize of the zero-padded region (stages::grid_area_resize), regions inside the
// frame, across its edges and beyond; the host reference test checks the same code on many more.
TEST(CudaKernels, GeneralAreaResizeMatchesOpenCv) {
  SKIP_WITHOUT_GPU();
  std::mt19937 rng(5);
  int regions = 0;
  for (int round = 0; round < 40; ++round) {
    const cv::Size frame(std::uniform_int_distribution<int>(64, 1280)(rng), std::uniform_int_distribution<int>(48, 720)(rng));
    cv::Mat img(frame, CV_8U);
    cv::randu(img, 0, 256);
    if (round % 2) cv::threshold(img, img, 200, 255, cv::THRESH_BINARY);
    const int side = std::uniform_int_distribution<int>(12, 240)(rng);
    const cv::Rect face(std::uniform_int_distribution<int>(-side, frame.width)(rng),
                        std::uniform_int_distribution<int>(-side, frame.height)(rng), side, side);
    const cv::Rect region = stages::grid_region(face);
    if (!stages::area_resize_is_general(region.size(), 40, 30)) continue;
    ++regions;
    const cv::Mat want = stages::grid_area_resize(img, face, 40, 30);
    const cv::Mat got = cuda_kernels::general_area_resize(img, region, 40, 30);
    EXPECT_EQ(cv::countNonZero(got != want), 0) << "frame " << frame << " region " << region;
  }
  EXPECT_GT(regions, 25);
}

TEST(CudaEquivalence, RealClipsEveryPreset) {
  SKIP_WITHOUT_GPU();
  const std::vector<fs::path> files = sasl_test::real_clips();
  int clips = 0;
  for (const auto& f : files) {
    Clip clip;
    clip.name = clip_name(f);
    try {
      clip.frames = read_clip(f);
    } catch (const Error& e) {
      std::printf("[cuda-vs-cpu] %s: not readable here (%s): skipped\n", f.string().c_str(), e.what());
      continue;
    }
    if (clip.frames.empty()) continue;
    ++clips;
    compare_presets(clip, false);
  }
  if (clips == 0)
    GTEST_SKIP() << "no real clip readable: " << sasl_test::real_missing("the real clips")
                 << " (without videoio: .y4m copies in $SASL_CUDA_CLIPS, tools/gpu-host/make_data.sh)";
}

TEST(CudaEquivalence, GeneratedClipsEveryPreset) {
  SKIP_WITHOUT_GPU();
  int clips = 0;
  for (const auto& f : sasl_test::carried_clips("procedural_")) {
    Clip clip;
    clip.name = clip_name(f);
    clip.frames = read_clip(f);
    if (clip.frames.empty()) continue;
    ++clips;
    compare_presets(clip, false);
  }
  const cv::Mat photo = astronaut();
  if (!photo.empty()) {
    // 640x480: 16x16 block means. 360x270: 9x9, width not a multiple of the column tile.
    // 336x252: not an integer ratio, so the features are resized on the host.
    for (const cv::Size size : {cv::Size(640, 480), cv::Size(360, 270), cv::Size(336, 252)}) {
      compare_presets(synthetic_clip(photo, size, 36, 1), true);
      ++clips;
    }
  } else {
    std::printf("[cuda-vs-cpu] astronaut.png not found: synthetic clips skipped\n");
  }
  if (clips == 0) GTEST_SKIP() << "no procedural clip in $SASL_CUDA_CLIPS (tools/gpu-host/make_data.sh) and no astronaut.png";
}

// Switches the code paths the presets leave alone: no motion dilation, no alignment, a longer
// frame-difference span, a short Gaussian-mixture history, other morphology sides, a skin gate in mod.
TEST(CudaEquivalence, ParameterVariants) {
  SKIP_WITHOUT_GPU();
  const cv::Mat photo = astronaut();
  if (photo.empty()) GTEST_SKIP() << "astronaut.png not found";
  const Clip clip = synthetic_clip(photo, {400, 300}, 30, 2);
  struct Variant {
    const char* name;
    Preset base;
    std::map<std::string, std::string> set;
  };
  const Variant variants[] = {
      {"default-nofill-noalign", Preset::Default, {{"motion_fill", "0"}, {"align_faces", "false"}}},
      {"default-span4-spread3", Preset::Default, {{"diff_span", "4"}, {"hue_spread", "3"}, {"erode_size", "0"}}},
      {"mod-gate-threshold10", Preset::Mod, {{"skin_sv_gate", "true"}, {"diff_threshold", "10"}, {"open_size", "0"}}},
      {"orig-history20-var30", Preset::Orig, {{"mog2_history", "20"}, {"mog2_var_threshold", "30"}}},
      {"default-big-elements", Preset::Default, {{"erode_size", "25"}, {"open_size", "31"}, {"dilate_size", "41"},
                                                 {"min_motion_pixels", "0"}}},
  };
  for (const auto& v : variants) {
    ExtractionParams p = ExtractionParams::for_preset(v.base);
    for (const auto& kv : v.set) set_param(p, kv.first, kv.second);
    compare_clip(clip, p, v.name, true);
  }
}

#ifdef SASL_CUDA_GPU_FACES
// The GPU Viola-Jones detector (CudaOptions::gpu_faces) in the whole pipeline, on the real and
// procedural clips: the faces it finds must be the host cascade's on at least 99% of frames.
TEST(CudaEquivalence, GpuFaceDetector) {
  SKIP_WITHOUT_GPU();
  std::vector<fs::path> files = sasl_test::carried_clips("real_");
  const auto procedural = sasl_test::carried_clips("procedural_");
  files.insert(files.end(), procedural.begin(), procedural.end());
  if (files.empty()) GTEST_SKIP() << "no .y4m clips in $SASL_CUDA_CLIPS (tools/gpu-host/make_data.sh)";
  g_gpu_faces = true;
  for (const auto& f : files) {
    Clip clip;
    clip.name = clip_name(f);
    clip.frames = read_clip(f);
    for (const Preset preset : {Preset::Orig, Preset::Mod})  // all faces vs the first (biggest) face
      compare_clip(clip, ExtractionParams::for_preset(preset), preset_name(preset), false);
  }
  g_gpu_faces = false;
}
#endif

#endif  // SASL_HAVE_CUDA
