// One exception type for every user-facing failure: the CLI prints what() as one line and exits
// non-zero, the Python module raises it as sasl.Error, the add-on reports it with self.report.
#pragma once
#include <stdexcept>
#include <string>

namespace sasl {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Thrown when the caller asked the work to stop (progress callback returned false, Esc in Blender).
class Cancelled : public Error {
 public:
  Cancelled() : Error("cancelled") {}
};

}  // namespace sasl
