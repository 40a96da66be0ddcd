// Files named by the user or by another file (a model names its cascade) are opened only when they
// are regular files: a pipe, socket or device would block the read or never end, and a folder
// gives a confusing error later. Internal to the native library.
#pragma once
#include <sys/stat.h>

#include <cstdint>
#include <string>

#include "sasl/error.hpp"

namespace sasl {

// Throws sasl::Error "cannot read WHAT 'PATH': ..." unless path is a regular file of at most
// max_bytes (0: any size).
inline void check_input_file(const std::string& path, const std::string& what, std::uintmax_t max_bytes = 0) {
  struct stat st {};
  const std::string head = "cannot read " + what + " '" + path + "': ";
  if (::stat(path.c_str(), &st) != 0) throw Error(head + "file not found");
  if (S_ISDIR(st.st_mode)) throw Error(head + "not a regular file (a folder)");
  if (!S_ISREG(st.st_mode)) throw Error(head + "not a regular file (a pipe, socket or device)");
  if (max_bytes && static_cast<std::uintmax_t>(st.st_size) > max_bytes)
    throw Error(head + "larger than " + std::to_string(max_bytes >> 20) + " MiB");
}

}  // namespace sasl
