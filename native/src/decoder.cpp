#include "sasl/decoder.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <map>

#include "sasl/analysis.hpp"
#include "sasl/error.hpp"

namespace sasl {

namespace {

constexpr double kProbabilityFloor = 1e-6;  // an SVM's "impossible" is not certain: bounded cost
constexpr double kThesisFps = 15.0;          // sigma's unit is cells per 1/15 s, the thesis's frame interval

std::string shortest(double v) {
  char buf[32];
  for (int precision = 6; precision <= 17; ++precision) {
    std::snprintf(buf, sizeof buf, "%.*g", precision, v);
    if (std::strtod(buf, nullptr) == v) break;
  }
  return buf;
}

const ParamInfo& find_info(const std::string& name) {
  for (const ParamInfo& p : decoder_param_table())
    if (name == p.name) return p;
  std::string known;
  for (const ParamInfo& p : decoder_param_table()) known += (known.empty() ? "" : ", ") + std::string(p.name);
  throw Error("unknown decoder parameter '" + name + "' (known: " + known + ")");
}

}  // namespace

const char* decoder_name(DecoderKind d) {
  switch (d) {
    case DecoderKind::None: return "none";
    case DecoderKind::Viterbi: return "viterbi";
    case DecoderKind::Smooth: return "smooth";
    case DecoderKind::Posterior: return "posterior";
  }
  return "none";
}

DecoderKind parse_decoder(const std::string& name) {
  if (name == "none") return DecoderKind::None;
  if (name == "viterbi") return DecoderKind::Viterbi;
  if (name == "smooth") return DecoderKind::Smooth;
  if (name == "posterior") return DecoderKind::Posterior;
  throw Error("unknown decoder '" + name + "' (use none, viterbi, posterior or smooth)");
}

const std::vector<ParamInfo>& decoder_param_table() {
  static const std::vector<ParamInfo> table = {
      {"decoder", ParamKind::Enum, "", "decoder",
       "How each frame's cells are chosen: none = each frame's SVM answer alone (the thesis); viterbi = the most "
       "likely path through the SVMs' probabilities under a motion prior; smooth = a majority filter that keeps holds; "
       "posterior = each frame's most likely cell given the whole video under the same prior as viterbi",
       0, 3, "none,viterbi,smooth,posterior"},
      {"prior_sigma", ParamKind::Float, "cells per 1/15 s", "decoder",
       "Viterbi and posterior: how far a wrist is expected to move between frames (the prior's spread; scaled with the time "
       "between processed frames)",
       0.05, 100, nullptr},
      {"prior_jump", ParamKind::Float, "probability", "decoder",
       "Viterbi and posterior: the chance, per step between processed frames, of a jump to any cell (bounds the cost of a fast real move)", 0, 0.999, nullptr},
      {"smooth_window", ParamKind::Int, "processed frames", "decoder",
       "Smooth: frames in the majority window centred on each frame", 3, 99, nullptr},
  };
  return table;
}

std::map<std::string, std::string> to_map(const DecoderParams& d) {
  return {{"decoder", decoder_name(d.decoder)},
          {"prior_sigma", shortest(d.prior_sigma)},
          {"prior_jump", shortest(d.prior_jump)},
          {"smooth_window", std::to_string(d.smooth_window)}};
}

void set_decoder_param(DecoderParams& d, const std::string& name, const std::string& value) {
  const ParamInfo& info = find_info(name);
  if (name == "decoder") d.decoder = parse_decoder(value);
  else if (name == "prior_sigma") d.prior_sigma = parse_param_number(info, value);
  else if (name == "prior_jump") d.prior_jump = parse_param_number(info, value);
  else d.smooth_window = static_cast<int>(parse_param_number(info, value));
}

DecoderParams decoder_from_map(const std::map<std::string, std::string>& values) {
  DecoderParams d;
  for (const auto& [k, v] : values) set_decoder_param(d, k, v);
  return d;
}

namespace {

// The hidden Markov model both probabilistic decoders share: cells as states, the motion prior as
// transitions (worked out once per gap between processed frames) and the SVM's probabilities,
// floored, as emissions. The constructor checks the input.
class CellModel {
 public:
  CellModel(const std::vector<const std::vector<double>*>& prob, const std::vector<int>& frames, const GridParams& grid,
            double fps, double sigma, double jump, const char* who)
      : prob_(prob), frames_(frames), C_(grid.cell_count()), sigma_(sigma), jump_(jump),
        rate_(fps > 0 && std::isfinite(fps) ? fps : kThesisFps) {
    const std::string name = who;
    const size_t T = prob.size();
    if (frames.size() != T)
      throw Error(name + ": " + std::to_string(T) + " probability rows but " + std::to_string(frames.size()) +
                  " frame numbers");
    if (!(sigma > 0) || !std::isfinite(sigma)) throw Error(name + ": sigma must be more than 0");
    if (!(jump >= 0 && jump < 1)) throw Error(name + ": jump must be in [0, 1)");
    for (size_t t = 0; t < T; ++t) {
      if (!prob[t] || static_cast<int>(prob[t]->size()) != C_)
        throw Error(name + ": frame " + std::to_string(frames[t]) + " has " +
                    std::to_string(prob[t] ? prob[t]->size() : 0) + " cell probabilities, the grid has " +
                    std::to_string(C_) + " cells (a model trained without probabilities cannot use " + name + ")");
      if (t > 0 && frames[t] <= frames[t - 1]) throw Error(name + ": frame numbers must increase");
    }
    d2_.resize(static_cast<size_t>(C_) * C_);
    for (int i = 0; i < C_; ++i) {
      const cv::Point a = cell_col_row(grid, i + 1);
      for (int j = 0; j < C_; ++j) {
        const cv::Point b = cell_col_row(grid, j + 1);
        const int d2 = (a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y);
        d2_[static_cast<size_t>(i) * C_ + j] = d2;
        max_d2_ = std::max(max_d2_, d2);
      }
    }
  }

  int cells() const { return C_; }
  size_t steps() const { return prob_.size(); }
  double emission(size_t t, int c) const { return std::max((*prob_[t])[c], kProbabilityFloor); }
  int gap(size_t t) const { return frames_[t] - frames_[t - 1]; }

  // Transition probabilities from i (row) to j (column) for a gap; log_domain: their logarithms.
  const std::vector<double>& transitions(int gap, bool log_domain) {
    auto& cache = log_domain ? log_by_gap_ : by_gap_;
    auto [it, fresh] = cache.try_emplace(gap);
    if (fresh) {
      const double s = sigma_ * std::max(gap, 1) * kThesisFps / rate_;
      // Squared distances are whole numbers of cells up to max_d2_: one exp per value, not per pair.
      std::vector<double> gauss(static_cast<size_t>(max_d2_) + 1);
      for (int v = 0; v <= max_d2_; ++v) gauss[v] = std::exp(-static_cast<double>(v) / (2 * s * s));
      std::vector<double>& a = it->second;
      a.resize(d2_.size());
      for (int i = 0; i < C_; ++i) {
        double* row = &a[static_cast<size_t>(i) * C_];
        double sum = 0;
        for (int j = 0; j < C_; ++j) sum += row[j] = gauss[static_cast<size_t>(d2_[static_cast<size_t>(i) * C_ + j])];
        for (int j = 0; j < C_; ++j) {
          const double p = (1 - jump_) * row[j] / sum + jump_ / C_;
          row[j] = log_domain ? std::log(std::max(p, 1e-300)) : p;
        }
      }
    }
    return it->second;
  }

 private:
  const std::vector<const std::vector<double>*>& prob_;
  const std::vector<int>& frames_;
  const int C_;
  const double sigma_, jump_, rate_;
  std::vector<int> d2_;  // squared distance between cell centres, in cells, i * C + j
  int max_d2_ = 0;
  std::map<int, std::vector<double>> by_gap_, log_by_gap_;
};

}  // namespace

std::vector<int> viterbi_cells(const std::vector<const std::vector<double>*>& prob, const std::vector<int>& frames,
                               const GridParams& grid, double fps, double sigma, double jump) {
  CellModel m(prob, frames, grid, fps, sigma, jump, "viterbi");
  const size_t T = m.steps();
  const int C = m.cells();
  if (T == 0) return {};
  std::vector<double> delta(C), next(C);
  std::vector<int> back(T * C, 0);
  for (int c = 0; c < C; ++c) delta[c] = std::log(m.emission(0, c));
  for (size_t t = 1; t < T; ++t) {
    const std::vector<double>& a = m.transitions(m.gap(t), true);
    int* from = &back[t * C];
    // Row by row (contiguous, so the compiler vectorises it): for every j the best i so far; the
    // strict > keeps the first of equals, as NumPy's argmax does.
    std::fill(next.begin(), next.end(), -std::numeric_limits<double>::infinity());
    std::fill(from, from + C, 0);
    for (int i = 0; i < C; ++i) {
      const double d = delta[i];
      const double* row = &a[static_cast<size_t>(i) * C];
      for (int j = 0; j < C; ++j) {
        const double v = d + row[j];
        const bool better = v > next[j];
        next[j] = better ? v : next[j];
        from[j] = better ? i : from[j];
      }
    }
    for (int j = 0; j < C; ++j) next[j] += std::log(m.emission(t, j));
    delta.swap(next);
  }
  std::vector<int> path(T);
  path[T - 1] = static_cast<int>(std::max_element(delta.begin(), delta.end()) - delta.begin());
  for (size_t t = T - 1; t > 0; --t) path[t - 1] = back[t * C + path[t]];
  for (int& c : path) ++c;
  return path;
}

std::vector<int> posterior_cells(const std::vector<const std::vector<double>*>& prob, const std::vector<int>& frames,
                                 const GridParams& grid, double fps, double sigma, double jump) {
  CellModel m(prob, frames, grid, fps, sigma, jump, "posterior");
  const size_t T = m.steps();
  const int C = m.cells();
  if (T == 0) return {};
  // Forward and backward passes in probabilities, each step normalised to sum 1 (the scale factors
  // cancel in the per-frame argmax); the jump floor keeps every transition above zero.
  std::vector<double> alpha(T * C), beta(T * C), tmp(C);
  auto normalise = [C](double* v) {
    double sum = 0;
    for (int c = 0; c < C; ++c) sum += v[c];
    for (int c = 0; c < C; ++c) v[c] /= sum;
  };
  for (int c = 0; c < C; ++c) alpha[c] = m.emission(0, c);
  normalise(&alpha[0]);
  for (size_t t = 1; t < T; ++t) {
    const std::vector<double>& a = m.transitions(m.gap(t), false);
    const double* prev = &alpha[(t - 1) * C];
    double* cur = &alpha[t * C];
    std::fill(cur, cur + C, 0.0);
    for (int i = 0; i < C; ++i) {
      const double p = prev[i];
      const double* row = &a[static_cast<size_t>(i) * C];
      for (int j = 0; j < C; ++j) cur[j] += p * row[j];
    }
    for (int j = 0; j < C; ++j) cur[j] *= m.emission(t, j);
    normalise(cur);
  }
  std::fill(&beta[(T - 1) * C], &beta[(T - 1) * C] + C, 1.0 / C);
  for (size_t t = T - 1; t > 0; --t) {
    const std::vector<double>& a = m.transitions(m.gap(t), false);
    const double* next = &beta[t * C];
    for (int j = 0; j < C; ++j) tmp[j] = m.emission(t, j) * next[j];
    double* cur = &beta[(t - 1) * C];
    for (int i = 0; i < C; ++i) {
      const double* row = &a[static_cast<size_t>(i) * C];
      double sum = 0;
      for (int j = 0; j < C; ++j) sum += row[j] * tmp[j];
      cur[i] = sum;
    }
    normalise(cur);
  }
  std::vector<int> cells(T);
  for (size_t t = 0; t < T; ++t) {
    int best = 0;
    double most = -1;
    for (int c = 0; c < C; ++c) {
      const double v = alpha[t * C + c] * beta[t * C + c];
      if (v > most) most = v, best = c;
    }
    cells[t] = best + 1;
  }
  return cells;
}

std::vector<int> smooth_cells(const std::vector<int>& cells, const std::vector<int>& frames, int window) {
  if (frames.size() != cells.size())
    throw Error("smooth: " + std::to_string(cells.size()) + " cells but " + std::to_string(frames.size()) +
                " frame numbers");
  const int T = static_cast<int>(cells.size());
  const int half = std::max(window / 2, 1);
  std::vector<int> out = cells;
  std::map<int, int> counts;
  for (int t = 0; t < T; ++t) {
    counts.clear();
    for (int i = std::max(0, t - half); i <= std::min(T - 1, t + half); ++i)
      if (std::abs(frames[i] - frames[t]) <= 2 * half) ++counts[cells[i]];
    // The most frequent cell (the smallest of equals, as NumPy's unique + argmax), if a strict majority.
    int best = cells[t], most = 0;
    for (const auto& [cell, n] : counts)
      if (n > most) best = cell, most = n;
    if (most > half) out[t] = best;
  }
  return out;
}

std::vector<int> decode_cells(const DecoderParams& params, const std::vector<int>& cells,
                              const std::vector<const std::vector<double>*>& prob, const std::vector<int>& frames,
                              const GridParams& grid, double fps) {
  switch (params.decoder) {
    case DecoderKind::None: return cells;
    case DecoderKind::Smooth: return smooth_cells(cells, frames, params.smooth_window);
    case DecoderKind::Viterbi: return viterbi_cells(prob, frames, grid, fps, params.prior_sigma, params.prior_jump);
    case DecoderKind::Posterior: return posterior_cells(prob, frames, grid, fps, params.prior_sigma, params.prior_jump);
  }
  return cells;
}

void decode_result(AnalysisResult& result, const GridParams& grid, const DecoderParams& params) {
  std::vector<size_t> rows;
  std::vector<int> frames;
  for (size_t i = 0; i < result.frames.size(); ++i) {
    FramePrediction& f = result.frames[i];
    f.svm_right_cell = f.cells.right_cell;
    f.svm_left_cell = f.cells.left_cell;
    if (f.features.processed && f.cells.right_cell > 0) {
      rows.push_back(i);
      frames.push_back(f.features.frame);
    }
  }
  if (params.decoder == DecoderKind::None || rows.empty()) return;

  auto decode_wrist = [&](bool right) {
    if (params.decoder == DecoderKind::Viterbi || params.decoder == DecoderKind::Posterior) {
      std::vector<const std::vector<double>*> prob;
      for (size_t r : rows) {
        const WristPrediction& w = result.frames[r].cells;
        prob.push_back(right ? &w.right_prob : &w.left_prob);
      }
      if (prob.front()->empty())
        throw Error(std::string("the ") + decoder_name(params.decoder) + " decoder needs the SVMs' per-cell "
                    "probabilities: the model was trained without them (train with probabilities, or use the smooth "
                    "decoder)");
      return decode_cells(params, {}, prob, frames, grid, result.fps);
    }
    std::vector<int> cells;
    for (size_t r : rows) cells.push_back(right ? result.frames[r].cells.right_cell : result.frames[r].cells.left_cell);
    return decode_cells(params, cells, {}, frames, grid, result.fps);
  };
  const std::vector<int> right = decode_wrist(true), left = decode_wrist(false);
  for (size_t k = 0; k < rows.size(); ++k) {
    WristPrediction& w = result.frames[rows[k]].cells;
    w.right_cell = right[k];
    w.left_cell = left[k];
    if (!w.right_prob.empty()) w.right_conf = static_cast<float>(w.right_prob[right[k] - 1]);
    if (!w.left_prob.empty()) w.left_conf = static_cast<float>(w.left_prob[left[k] - 1]);
  }
}

}  // namespace sasl
