// Files replaced whole: a reader of the target sees the old file or the new one, never part of
// either, and once the call returns the new file survives a crash. The content goes to a temporary
// file in the target's folder, is flushed and fsynced, then renamed over the target, and the folder
// is fsynced so that the rename itself is on disk. The temporary file is removed on any failure and
// the old file is left as it was. Every failure throws sasl::Error naming the target's path.
#pragma once
#include <functional>
#include <string>
#include <string_view>

namespace sasl {

// A name for a temporary file beside path: path + ".tmp-<pid>-<n>", unique among the process's
// threads and among processes.
std::string temporary_path_beside(const std::string& path);

// Makes the temporary file tmp (written and closed by the caller) the file at path: fsyncs tmp,
// renames it over path and fsyncs the folder. On failure removes tmp and throws sasl::Error.
// kind names what is written in the message ("model file" gives "cannot write model file '...'").
void replace_with_temporary(const std::string& tmp, const std::string& path, std::string_view kind = {});

// Writes the file at path through write(tmp), which must write the whole content to the file named
// tmp and close it. Refuses a folder that does not exist before calling write. If write throws, tmp
// is removed and the exception passes on unchanged.
void write_file_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& write,
                           std::string_view kind = {});

// Writes data as the whole content of the file at path, the same way.
void write_file_atomically(const std::string& path, std::string_view data, std::string_view kind = {});

}  // namespace sasl
