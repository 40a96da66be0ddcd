// Face tracking: search near the previous frame's face instead of the whole frame.
//
// Every detector takes the face that pipeline::FaceContinuity says: while the previous frame had a
// face, the biggest one near it (grouped from the cascade windows inside the previous face grown by
// face_track_margin face widths on every side, with a side from the previous width /
// face_track_size to x face_track_size); with none near, and at least every face_track_every
// frames, the biggest face anywhere. The plain detector finds the near faces by searching the whole
// frame and grouping the raw hits inside the region; the tracker scans the windows there only. It
// runs the preset's search (pipeline::find_biggest_face: the same bands, the same stop rule) with
// the host port of OpenCV's scan (cascade_scan.hpp), which finds exactly the raw hits the
// whole-frame scan finds in a region, and it scans every scale of each band that reaches the near
// sizes (a group's side lies between its windows'), so the same hits are grouped and the near
// faces are the plain detector's. A whole-frame search (the same port over the whole frame: the
// plain path's detectMultiScale hits, tested equal) runs when there is no previous face, when the
// local search finds none near, and at least every face_track_every frames.
//
// Both searches share a frame's work out over the pool's threads (share_work) without changing
// the hits: each scale is resized once, then its window rows are scanned in parts (rows are
// independent in OpenCV's scan), and a scale that two of find_biggest_face's bands share is scanned
// once.
//
// Internal to the native library and the CUDA backend; not installed.
#pragma once
#include <memory>

#include "sasl/detail/cascade_scan.hpp"
#include "sasl/detail/pipeline.hpp"

namespace sasl {
class TaskPool;
}

namespace sasl::pipeline {

class FaceTracker final : public FaceDetector {
 public:
  // cascade: the preset's cascade, read for the port (read_cascade).
  FaceTracker(const ExtractionParams& p, detail::cascade::Cascade cascade);
  bool detect(const GreyFrame& grey, cv::Rect& face) override;
  // From now on, scan the local search's scales on this pool's threads too (the thread calling
  // detect() takes part; null: on that thread alone). The hits, and so the faces, are the same.
  void share_work(TaskPool* pool) { pool_ = pool; }

  // What the searches did so far (tests, diagnostics).
  int local_searches() const { return local_searches_; }  // frames searched near the previous face
  int local_misses() const { return local_misses_; }      // of those, frames where it found none
  int whole_searches() const { return whole_searches_; }  // whole-frame searches

 private:
  // find_biggest_face over the windows inside near's region (null: the whole frame), near faces
  // only when near is given.
  bool search(const cv::Mat& grey, const NearSearch* near, cv::Rect& face);
  void scan(const cv::Mat& grey, const std::vector<detail::cascade::Layer>& layers, const cv::Rect& region);

  struct LayerScan {  // one scale of the current search
    detail::cascade::Layer layer;
    cv::Mat resized;
    int parts = 1;
    std::vector<std::vector<cv::Rect>> part_hits;  // each part's hits, joined in part order
  };

  ExtractionParams p_;
  detail::cascade::Cascade cascade_;
  TaskPool* pool_ = nullptr;
  std::vector<LayerScan> layer_scans_;  // [0, scanned_): the scales the current search has scanned
  int scanned_ = 0;
  std::vector<detail::cascade::ScanBuffers> buffers_;  // one per part scanned at once
  std::vector<cv::Rect> hits_;
  FaceContinuity continuity_;  // the previous face, and when to search the whole frame
  int local_searches_ = 0, local_misses_ = 0, whole_searches_ = 0;
};

}  // namespace sasl::pipeline
