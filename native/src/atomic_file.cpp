// Atomic file replacement: temporary file beside the target, fsync, rename, fsync of the folder.
#include "sasl/atomic_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <system_error>

#include "sasl/error.hpp"

namespace sasl {

namespace {

std::string cannot_write(const std::string& path, std::string_view kind) {
  std::string s = "cannot write ";
  if (!kind.empty()) s.append(kind).append(" ");
  return s + "'" + path + "'";
}

// The folder holding path ("." for a bare file name).
std::string folder_of(const std::string& path) {
  const std::string parent = std::filesystem::path(path).parent_path().string();
  return parent.empty() ? std::string(".") : parent;
}

// fsync of the file or folder at path, opened read-only; returns an empty string or the step and
// reason that failed.
std::string sync_path(const std::string& path, bool folder) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | (folder ? O_DIRECTORY : 0));
  if (fd < 0) return std::string(folder ? "open folder: " : "open: ") + std::strerror(errno);
  int rc;
  do rc = ::fsync(fd);
  while (rc != 0 && errno == EINTR);
  // EINVAL: a file system that cannot sync this kind of file; there is nothing more to wait for.
  if (rc != 0 && errno != EINVAL) {
    const std::string reason = std::string(folder ? "fsync folder: " : "fsync: ") + std::strerror(errno);
    ::close(fd);
    return reason;
  }
  if (::close(fd) != 0 && !folder) return std::string("close: ") + std::strerror(errno);
  return {};
}

}  // namespace

std::string temporary_path_beside(const std::string& path) {
  static std::atomic<unsigned> counter{0};
  return path + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++);
}

void replace_with_temporary(const std::string& tmp, const std::string& path, std::string_view kind) {
  auto fail = [&](const std::string& reason) {
    std::remove(tmp.c_str());
    throw Error(cannot_write(path, kind) + ": " + reason);
  };
  if (const std::string reason = sync_path(tmp, false); !reason.empty()) fail(reason);
  if (std::rename(tmp.c_str(), path.c_str()) != 0) fail(std::string("rename: ") + std::strerror(errno));
  // The new file is in place; what remains is making the rename durable.
  if (const std::string reason = sync_path(folder_of(path), true); !reason.empty())
    throw Error(cannot_write(path, kind) + ": " + reason);
}

void write_file_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& write,
                           std::string_view kind) {
  const std::string folder = folder_of(path);
  std::error_code ec;
  if (!std::filesystem::is_directory(folder, ec))
    throw Error(cannot_write(path, kind) + ": folder '" + folder + "' does not exist");
  const std::string tmp = temporary_path_beside(path);
  try {
    write(tmp);
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
  replace_with_temporary(tmp, path, kind);
}

void write_file_atomically(const std::string& path, std::string_view data, std::string_view kind) {
  write_file_atomically(
      path,
      [&](const std::string& tmp) {
        const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd < 0) throw Error(cannot_write(path, kind) + ": " + std::strerror(errno));
        size_t done = 0;
        while (done < data.size()) {
          const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
          if (n < 0 && errno == EINTR) continue;
          if (n <= 0) {
            const std::string reason = n < 0 ? std::strerror(errno) : "no space left";
            ::close(fd);
            throw Error(cannot_write(path, kind) + ": " + reason);
          }
          done += static_cast<size_t>(n);
        }
        if (::close(fd) != 0) throw Error(cannot_write(path, kind) + ": close: " + std::strerror(errno));
      },
      kind);
}

}  // namespace sasl
