// The temporal decoders (native/src/decoder.cpp: viterbi, posterior, smooth): what each is for, on made-up sequences whose
// answer is known, their parameters, and analyse_video with a decoder on the bundled clip and
// model (the decoder's cells are those of viterbi_cells over the same probabilities, the SVMs' own
// cells are kept). tests/python/test_decoder.py compares both with the Python reference of
// tools/evaluate.py on random sequences.
#include <gtest/gtest.h>

#include <algorithm>
#include <string>
#include <vector>

#include "sasl/analysis.hpp"
#include "sasl/decoder.hpp"
#include "sasl/error.hpp"
#include "sasl/model.hpp"
#include "sasl/video.hpp"
#include "test_paths.hpp"

using namespace sasl;

namespace {

const GridParams kGrid;  // 14 x 12

// A probability row peaked at `cell` (1-based) with `peak`, the rest spread evenly.
std::vector<double> peaked(int cell, double peak = 0.8) {
  std::vector<double> p(kGrid.cell_count(), (1 - peak) / (kGrid.cell_count() - 1));
  p[cell - 1] = peak;
  return p;
}

int cell_at(int col, int row) { return row * kGrid.cols + col + 1; }

std::vector<int> run_viterbi(const std::vector<std::vector<double>>& rows, std::vector<int> frames = {},
                             double fps = 15, double sigma = 1, double jump = 0.01) {
  if (frames.empty())
    for (size_t t = 0; t < rows.size(); ++t) frames.push_back(static_cast<int>(t));
  std::vector<const std::vector<double>*> ptrs;
  for (const auto& r : rows) ptrs.push_back(&r);
  return viterbi_cells(ptrs, frames, kGrid, fps, sigma, jump);
}

std::vector<int> iota_frames(size_t n) {
  std::vector<int> f(n);
  for (size_t i = 0; i < n; ++i) f[i] = static_cast<int>(i);
  return f;
}

}  // namespace

TEST(Decoder, ViterbiRemovesAOneFrameExcursion) {
  const int hold = cell_at(5, 6), far = cell_at(12, 1);
  std::vector<std::vector<double>> rows(11, peaked(hold));
  rows[5] = peaked(far, 0.6);  // the SVM's mistake on one frame, a hand's length away
  const std::vector<int> path = run_viterbi(rows);
  EXPECT_EQ(path, std::vector<int>(11, hold));
}

TEST(Decoder, ViterbiFollowsASteadyMoveAndAHeldJump) {
  std::vector<std::vector<double>> rows;
  std::vector<int> expected;
  for (int col = 1; col <= 10; ++col) rows.push_back(peaked(cell_at(col, 4))), expected.push_back(cell_at(col, 4));
  // A fast move across the grid that then holds is real, not an excursion: the jump prior lets it through.
  for (int k = 0; k < 6; ++k) rows.push_back(peaked(cell_at(2, 11))), expected.push_back(cell_at(2, 11));
  EXPECT_EQ(run_viterbi(rows), expected);
}

TEST(Decoder, ViterbiPriorWidensWithTheTimeBetweenFrames) {
  // Frame 0 sure of cell A; the next processed frame slightly prefers B, three columns away. One
  // frame later the hand cannot have gone that far; eight frames later it can.
  const int a = cell_at(4, 5), b = cell_at(7, 5);
  std::vector<double> second(kGrid.cell_count(), 0.05 / (kGrid.cell_count() - 2));
  second[a - 1] = 0.45, second[b - 1] = 0.5;
  const std::vector<std::vector<double>> rows = {peaked(a, 0.9), second};
  EXPECT_EQ(run_viterbi(rows, {0, 1}), (std::vector<int>{a, a}));
  EXPECT_EQ(run_viterbi(rows, {0, 8}), (std::vector<int>{a, b}));
  // The same gap in time at 30 frames/s is twice as many frames.
  EXPECT_EQ(run_viterbi(rows, {0, 8}, 30), (std::vector<int>{a, a}));
  EXPECT_EQ(run_viterbi(rows, {0, 16}, 30), (std::vector<int>{a, b}));
}

TEST(Decoder, ViterbiWithoutThePriorIsTheArgmax) {
  // jump close to 1: every cell as likely next, so each frame's own best cell wins.
  std::vector<std::vector<double>> rows;
  std::vector<int> expected;
  for (int k = 0; k < 8; ++k) {
    const int c = 1 + (k * 37) % kGrid.cell_count();
    rows.push_back(peaked(c, 0.5));
    expected.push_back(c);
  }
  EXPECT_EQ(run_viterbi(rows, {}, 15, 1, 0.999), expected);
}

TEST(Decoder, ViterbiRefusesInputThatDoesNotFit) {
  EXPECT_TRUE(run_viterbi({}).empty());
  const std::vector<double> short_row(10, 0.1);
  std::vector<const std::vector<double>*> rows = {&short_row};
  EXPECT_THROW(viterbi_cells(rows, {0}, kGrid, 15, 1, 0.01), Error);
  const auto p = peaked(3);
  rows = {&p, &p};
  EXPECT_THROW(viterbi_cells(rows, {0}, kGrid, 15, 1, 0.01), Error);     // one frame number for two rows
  EXPECT_THROW(viterbi_cells(rows, {3, 3}, kGrid, 15, 1, 0.01), Error);  // frames must increase
  EXPECT_THROW(viterbi_cells(rows, {0, 1}, kGrid, 15, 0, 0.01), Error);  // sigma
  EXPECT_THROW(viterbi_cells(rows, {0, 1}, kGrid, 15, 1, 1.0), Error);   // jump
  EXPECT_NO_THROW(viterbi_cells(rows, {0, 1}, kGrid, 0, 1, 0.01));       // unknown fps: the thesis's 15
}

TEST(Decoder, PosteriorRemovesAnExcursionAndFollowsAMove) {
  const int hold = cell_at(5, 6), far = cell_at(12, 1);
  std::vector<std::vector<double>> rows(11, peaked(hold));
  rows[5] = peaked(far, 0.6);
  std::vector<const std::vector<double>*> ptrs;
  for (const auto& r : rows) ptrs.push_back(&r);
  EXPECT_EQ(posterior_cells(ptrs, iota_frames(rows.size()), kGrid, 15, 1, 0.01), std::vector<int>(11, hold));

  std::vector<std::vector<double>> moving;
  std::vector<int> expected;
  for (int col = 1; col <= 10; ++col) moving.push_back(peaked(cell_at(col, 4))), expected.push_back(cell_at(col, 4));
  ptrs.clear();
  for (const auto& r : moving) ptrs.push_back(&r);
  EXPECT_EQ(posterior_cells(ptrs, iota_frames(moving.size()), kGrid, 15, 1, 0.01), expected);
  // A frame the SVM cannot decide (flat probabilities) between two sure ones takes their cell.
  std::vector<std::vector<double>> unsure = {peaked(hold, 0.9), std::vector<double>(kGrid.cell_count(), 1.0 / 168),
                                             peaked(hold, 0.9)};
  ptrs.clear();
  for (const auto& r : unsure) ptrs.push_back(&r);
  EXPECT_EQ(posterior_cells(ptrs, {0, 1, 2}, kGrid, 15, 1, 0.01), std::vector<int>(3, hold));
  EXPECT_THROW(posterior_cells(ptrs, {0, 1}, kGrid, 15, 1, 0.01), Error);
  EXPECT_THROW(posterior_cells(ptrs, {0, 1, 2}, kGrid, 15, 1, 1.0), Error);
}

TEST(Decoder, SmoothKeepsHoldsAndMotion) {
  // An isolated flip inside a hold goes; a steady move (no majority anywhere) stays as it was.
  std::vector<int> hold = {7, 7, 7, 40, 7, 7, 7};
  EXPECT_EQ(smooth_cells(hold, iota_frames(hold.size()), 5), std::vector<int>(7, 7));
  const std::vector<int> move = {1, 2, 3, 4, 5, 6, 7, 8};
  EXPECT_EQ(smooth_cells(move, iota_frames(move.size()), 5), move);
  // Two frames of a new hold at the end are not a majority of a full window: kept.
  const std::vector<int> change = {9, 9, 9, 9, 20, 20, 20, 20};
  EXPECT_EQ(smooth_cells(change, iota_frames(change.size()), 5), change);
  // Frames far apart in the video do not vote for each other.
  EXPECT_EQ(smooth_cells(hold, {0, 10, 20, 30, 40, 50, 60}, 5), hold);
  EXPECT_THROW(smooth_cells(hold, {0, 1}, 5), Error);
}

TEST(Decoder, ParametersRoundTripAndAreChecked) {
  DecoderParams d;
  EXPECT_EQ(d.decoder, DecoderKind::None);
  set_decoder_param(d, "decoder", "viterbi");
  set_decoder_param(d, "prior_sigma", "1.5");
  set_decoder_param(d, "prior_jump", "0.02");
  set_decoder_param(d, "smooth_window", "7");
  const auto map = to_map(d);
  EXPECT_EQ(map.at("decoder"), "viterbi");
  EXPECT_EQ(map.at("prior_sigma"), "1.5");
  EXPECT_EQ(map.at("prior_jump"), "0.02");
  EXPECT_EQ(map.at("smooth_window"), "7");
  const DecoderParams back = decoder_from_map(map);
  EXPECT_EQ(back.decoder, DecoderKind::Viterbi);
  EXPECT_DOUBLE_EQ(back.prior_sigma, 1.5);
  EXPECT_EQ(decoder_param_table().size(), map.size());
  EXPECT_THROW(set_decoder_param(d, "decoder", "kalman"), Error);
  EXPECT_THROW(set_decoder_param(d, "prior_sigma", "0"), Error);
  EXPECT_THROW(set_decoder_param(d, "prior_jump", "1"), Error);
  EXPECT_THROW(set_decoder_param(d, "smooth_window", "4.5"), Error);
  EXPECT_THROW(set_decoder_param(d, "window", "5"), Error);
}

TEST(Decoder, DecodeResultKeepsTheSvmCells) {
  AnalysisResult r;
  r.fps = 15;
  const int hold = cell_at(6, 6), far = cell_at(0, 11);
  for (int i = 0; i < 9; ++i) {
    FramePrediction f;
    f.features.frame = i;
    f.features.processed = i != 2;  // an unprocessed frame in the middle keeps no cells
    if (f.features.processed) {
      const int c = i == 5 ? far : hold;
      f.cells.right_cell = c, f.cells.left_cell = hold;
      f.cells.right_prob = peaked(c, 0.7), f.cells.left_prob = peaked(hold, 0.7);
      f.cells.right_conf = f.cells.left_conf = 0.7f;
    }
    r.frames.push_back(f);
  }
  AnalysisResult smooth = r;
  decode_result(r, kGrid, DecoderParams{DecoderKind::Viterbi});
  EXPECT_EQ(r.frames[5].svm_right_cell, far);
  EXPECT_EQ(r.frames[5].cells.right_cell, hold);
  EXPECT_NEAR(r.frames[5].cells.right_conf, 0.3 / 167, 1e-6);  // the SVM's probability of the decoded cell
  EXPECT_EQ(r.frames[2].cells.right_cell, 0);
  EXPECT_EQ(r.frames[2].svm_right_cell, 0);
  for (const auto& f : r.frames)
    if (f.features.processed) EXPECT_EQ(f.cells.left_cell, hold);

  AnalysisResult post = smooth;
  decode_result(post, kGrid, DecoderParams{DecoderKind::Posterior});
  EXPECT_EQ(post.frames[5].cells.right_cell, hold);
  EXPECT_EQ(post.frames[5].svm_right_cell, far);
  decode_result(smooth, kGrid, DecoderParams{DecoderKind::Smooth});
  EXPECT_EQ(smooth.frames[5].cells.right_cell, hold);
  EXPECT_EQ(smooth.frames[5].svm_right_cell, far);

  // Without probabilities (a model trained without them) viterbi cannot run, smooth can.
  for (auto& f : smooth.frames) f.cells.right_prob.clear(), f.cells.left_prob.clear();
  EXPECT_THROW(decode_result(smooth, kGrid, DecoderParams{DecoderKind::Viterbi}), Error);
  EXPECT_THROW(decode_result(smooth, kGrid, DecoderParams{DecoderKind::Posterior}), Error);
  EXPECT_NO_THROW(decode_result(smooth, kGrid, DecoderParams{DecoderKind::Smooth}));
}

TEST(Decoder, AnalyseVideoDecodesTheSvmProbabilities) {
  const std::string clip = sasl_test::source_dir() + "/examples/demo_signer.mp4";
  try {
    open_video(clip);
  } catch (const Error& e) {  // a GPU host may have no videoio
    GTEST_SKIP() << e.what();
  }
  const WristModel model = WristModel::load(sasl_test::source_dir() + "/models/default.saslmodel");
  const ExtractionParams params = model.extraction;
  const AnalysisResult plain = analyse_video(clip, params, &model, AnalysisOptions{});
  AnalysisOptions with;
  with.decoder.decoder = DecoderKind::Viterbi;
  with.keep_probabilities = false;  // the decoder keeps them until it has run, then they go
  const AnalysisResult decoded = analyse_video(clip, params, &model, with);
  ASSERT_EQ(plain.frames.size(), decoded.frames.size());
  EXPECT_EQ(decoded.decoder, DecoderKind::Viterbi);

  std::vector<const std::vector<double>*> right, left;
  std::vector<int> frames;
  for (const auto& f : plain.frames)
    if (f.features.processed) right.push_back(&f.cells.right_prob), left.push_back(&f.cells.left_prob),
        frames.push_back(f.features.frame);
  ASSERT_GT(frames.size(), 20u);
  const auto r = viterbi_cells(right, frames, model.grid, plain.fps, 1, 0.01);
  const auto l = viterbi_cells(left, frames, model.grid, plain.fps, 1, 0.01);
  size_t k = 0, changed = 0;
  for (size_t i = 0; i < plain.frames.size(); ++i) {
    const FramePrediction &p = plain.frames[i], &d = decoded.frames[i];
    EXPECT_EQ(d.svm_right_cell, p.cells.right_cell);
    EXPECT_EQ(d.svm_left_cell, p.cells.left_cell);
    EXPECT_TRUE(d.cells.right_prob.empty());
    if (!p.features.processed) continue;
    EXPECT_EQ(d.cells.right_cell, r[k]) << "frame " << i;
    EXPECT_EQ(d.cells.left_cell, l[k]) << "frame " << i;
    changed += (d.cells.right_cell != p.cells.right_cell) + (d.cells.left_cell != p.cells.left_cell);
    ++k;
  }
  EXPECT_GT(changed, 0u);  // the decoder did something on this clip
  std::printf("[decoder] demo_signer: %zu processed frames, viterbi changed %zu of %zu wrist cells\n", k, changed, 2 * k);

  // A model trained without probabilities is refused before any work.
  AnalysisOptions no_prob = with;
  no_prob.with_probabilities = false;
  EXPECT_THROW(analyse_video(clip, params, &model, no_prob), Error);
}
