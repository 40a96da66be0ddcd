// Temporal decoding of the per-frame wrist cells (beyond the thesis). The SVMs decide each
// frame alone; hands move smoothly, so a decoder over a video's processed frames removes isolated
// mistakes. docs/accuracy.md measures the effect on held-out subjects. Parameters: one struct and
// one table (as params.hpp), which the CLI's flags, the Python module and the Blender panel use.
#pragma once
#include <map>
#include <string>
#include <vector>

#include "sasl/grid.hpp"
#include "sasl/params.hpp"

namespace sasl {

struct AnalysisResult;

enum class DecoderKind { None = 0, Viterbi = 1, Smooth = 2, Posterior = 3 };

struct DecoderParams {
  DecoderKind decoder = DecoderKind::None;  // none: the SVMs' own cells (the thesis's method)
  double prior_sigma = 1.0;  // viterbi, posterior: the motion prior's spread, cells per 1/15 s (scaled by the gap and fps)
  double prior_jump = 0.01;  // viterbi, posterior: probability per step of a jump to any cell, [0, 1)
  int smooth_window = 5;       // processed frames in the majority window
};

const char* decoder_name(DecoderKind d);
DecoderKind parse_decoder(const std::string& name);  // throws sasl::Error on an unknown name

// Every field: name, kind, unit, help, range; "decoder" is an Enum of none,viterbi,smooth,posterior.
const std::vector<ParamInfo>& decoder_param_table();
std::map<std::string, std::string> to_map(const DecoderParams& d);
void set_decoder_param(DecoderParams& d, const std::string& name, const std::string& value);  // throws
DecoderParams decoder_from_map(const std::map<std::string, std::string>& values);            // throws

// The most likely cell sequence of one wrist given the SVM's per-cell probabilities and a motion
// prior. prob: T rows of grid.cell_count() values (cell c at index c-1), the processed frames in
// order; frames: their video frame numbers (a gap widens the prior in proportion). Transition from
// cell i to j: a Gaussian in the distance between the cell centres with s = sigma * gap * 15 / fps,
// normalised over j, mixed with a jump to any cell: (1 - jump) g(i,j) / sum_j g(i,j) + jump / C.
// Emissions log max(p, 1e-6); uniform start. Returns T cells (1-based). Throws sasl::Error on
// sizes that do not fit or parameters out of range.
std::vector<int> viterbi_cells(const std::vector<const std::vector<double>*>& prob, const std::vector<int>& frames,
                               const GridParams& grid, double fps, double sigma, double jump);

// The same model (motion prior, emissions) decoded frame by frame instead of as one path: each
// frame's cell of highest probability given the whole sequence (forward-backward), which maximises
// the expected number of exact frames where Viterbi maximises the probability of the whole path.
// Same arguments and checks as viterbi_cells.
std::vector<int> posterior_cells(const std::vector<const std::vector<double>*>& prob, const std::vector<int>& frames,
                                 const GridParams& grid, double fps, double sigma, double jump);

// A majority filter that keeps holds. With h = max(window / 2, 1): each processed frame takes the
// cell that more than h of its window agree on, the window being the processed frames up to h
// before and after it that are at most 2h video frames away; without such a majority (the hand is
// moving) it keeps its own cell. Needs no probabilities.
std::vector<int> smooth_cells(const std::vector<int>& cells, const std::vector<int>& frames, int window);

// One wrist's sequence decoded as `params` say: none returns cells, smooth works on cells, viterbi
// and posterior on prob (the other may be empty). The one dispatch decode_result and the module use.
std::vector<int> decode_cells(const DecoderParams& params, const std::vector<int>& cells,
                              const std::vector<const std::vector<double>*>& prob, const std::vector<int>& frames,
                              const GridParams& grid, double fps);

// Decodes both wrists of a result's processed frames in place: FramePrediction::cells becomes the
// decoder's (confidence: the SVM's probability of that cell), svm_right_cell / svm_left_cell keep
// the SVMs' own. viterbi and posterior need the per-cell probabilities (a model trained with probabilities);
// throws sasl::Error otherwise. DecoderKind::None leaves the cells as they are.
void decode_result(AnalysisResult& result, const GridParams& grid, const DecoderParams& params);

}  // namespace sasl
