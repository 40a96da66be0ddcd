// Signer exemplars: a few frames of one signer whose wrist cells a person has confirmed or
// corrected, kept in a model beside its SVMs. A frame that looks like an exemplar (squared distance
// between the 40x30 feature images) takes the exemplars' cells as votes; the SVMs' probabilities
// weigh in with `prior`, so cells the signer never showed stay the SVMs' (docs/design.md,
// "Calibrating to one signer").
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "sasl/grid.hpp"

namespace sasl {

struct WristPrediction;

struct SignerExemplars {
  int features = 0;                   // values per exemplar (feature_width x feature_height)
  std::vector<uint8_t> values;        // exemplars x features, 0..255 as the feature images are
  std::vector<int> right_cells, left_cells;  // per exemplar; 0: that wrist was not given
  double scale_right = 1, scale_left = 1;    // squared distance at which a vote counts half
  int k = 3;                          // nearest exemplars that vote, per wrist
  double neighbour_vote = 0.3;        // vote for each of the 8 cells next to an exemplar's cell
  double prior = 0.5;                 // weight of the SVMs' probabilities against the votes

  int count() const { return static_cast<int>(right_cells.size()); }
  bool empty() const { return right_cells.empty(); }
  // Adds one exemplar (features in [0, 1], as the classifier takes them); cells 0 where not given.
  void add(const float* row, int right_cell, int left_cell);
  // The distance scales: per wrist, the median over its exemplars of the squared distance to the
  // nearest other exemplar (with one exemplar, its squared norm; at least 1).
  void set_scales();
  // Revises one frame's prediction in place: cells, confidences and probabilities (filled from the
  // cell alone where the SVMs gave none) become the votes plus prior x probabilities, normalised.
  void apply(const float* row, const GridParams& grid, WristPrediction& p) const;

  // Text form inside a model file (model.cpp): one line per exemplar, "right left v1 ... vN".
  std::string to_text() const;
  static SignerExemplars from_text(std::string_view text, int features, int cell_count);
};

}  // namespace sasl
