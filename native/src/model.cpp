// The .saslmodel file (docs/formats.md, "Model file") and prediction with both wrist SVMs.
#include "sasl/model.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <climits>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <future>
#include <map>
#include <mutex>
#include <set>
#include <string_view>
#include <system_error>

#include <zlib.h>

#include "batched_svm.hpp"
#include "input_file.hpp"
#include "sasl/atomic_file.hpp"
#include "sasl/error.hpp"
#include "svm_handle.hpp"

namespace sasl {

namespace {

// ---------------------------------------------------------------------------------------------
// Text helpers. Numbers go through to_chars/from_chars: exact round trips, and independent of the
// process locale (Blender or Python may set one with a decimal comma).

std::string format_number(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

bool parse_number(std::string_view s, double& v) {
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return r.ec == std::errc() && r.ptr == s.data() + s.size() && std::isfinite(v);
}

template <typename Int>
bool parse_integer(std::string_view s, Int& v) {
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

// A piece of file content fit for a one-line error message.
std::string snippet(std::string_view s) {
  std::string out;
  for (char c : s.substr(0, 40)) out += (c >= 32 && c < 127) ? c : '?';
  return "'" + out + (s.size() > 40 ? "...'" : "'");
}

// Header values are one line each: backslash, newline and carriage return are escaped.
std::string escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '\\') out += "\\\\";
    else if (c == '\n') out += "\\n";
    else if (c == '\r') out += "\\r";
    else out += c;
  }
  return out;
}

std::string unescape(std::string_view s) {
  std::string out;
  for (size_t i = 0; i < s.size(); ++i) {
    if (s[i] != '\\') {
      out += s[i];
      continue;
    }
    const char next = i + 1 < s.size() ? s[++i] : '\0';
    if (next == '\\') out += '\\';
    else if (next == 'n') out += '\n';
    else if (next == 'r') out += '\r';
    else throw Error("bad escape in value " + snippet(s));
  }
  return out;
}

std::vector<std::string_view> split_tokens(std::string_view line) {
  std::vector<std::string_view> out;
  size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    size_t j = i;
    while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
    if (j > i) out.push_back(line.substr(i, j - i));
    i = j;
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// libsvm reads and writes models only through file names. A memfd gives it one without touching
// the disk: /proc/self/fd/N opens the in-memory file afresh, at offset 0.

class MemoryFile {
 public:
  MemoryFile() : fd_(memfd_create("sasl-svm", MFD_CLOEXEC)) {
    if (fd_ < 0) throw Error(std::string("memfd_create failed: ") + std::strerror(errno));
  }
  ~MemoryFile() { close(fd_); }
  MemoryFile(const MemoryFile&) = delete;
  MemoryFile& operator=(const MemoryFile&) = delete;

  std::string path() const { return "/proc/self/fd/" + std::to_string(fd_); }

  void write_all(std::string_view data) {
    size_t done = 0;
    while (done < data.size()) {
      const ssize_t n = pwrite(fd_, data.data() + done, data.size() - done, static_cast<off_t>(done));
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) throw Error(std::string("writing an in-memory SVM file failed: ") + std::strerror(errno));
      done += static_cast<size_t>(n);
    }
  }

  std::string read_all() const {
    struct stat st {};
    if (fstat(fd_, &st) != 0) throw Error(std::string("reading an in-memory SVM file failed: ") + std::strerror(errno));
    std::string data(static_cast<size_t>(st.st_size), '\0');
    size_t done = 0;
    while (done < data.size()) {
      const ssize_t n = pread(fd_, &data[done], data.size() - done, static_cast<off_t>(done));
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) throw Error(std::string("reading an in-memory SVM file failed: ") + std::strerror(errno));
      done += static_cast<size_t>(n);
    }
    return data;
  }

 private:
  int fd_;
};

// svm_save_model and svm_load_model switch the process locale to "C" and back, and
// svm_load_model reads through a static line buffer: neither may run on two threads at once.
std::mutex libsvm_file_mutex;

std::string svm_to_text(const svm_model* model) {
  MemoryFile file;
  int rc;
  {
    std::lock_guard<std::mutex> lock(libsvm_file_mutex);
    rc = svm_save_model(file.path().c_str(), model);
  }
  if (rc != 0) throw Error("libsvm could not write an SVM");
  return file.read_all();
}

svm_model* svm_from_text(std::string_view text) {
  MemoryFile file;
  file.write_all(text);
  std::lock_guard<std::mutex> lock(libsvm_file_mutex);
  return svm_load_model(file.path().c_str());
}

// ---------------------------------------------------------------------------------------------
// svm_load_model trusts its input: a short SV line, a missing nr_sv or a huge nr_class makes it
// (or a later svm_predict) read or write out of bounds. So a section is checked against the layout
// that libsvm 3.24's svm_save_model writes for a C-SVC RBF model before libsvm sees it.
void check_libsvm_text(std::string_view text, int feature_size, int cell_count) {
  if (text.empty()) throw Error("empty");
  if (text.back() != '\n') throw Error("no newline at the end (truncated)");
  std::vector<std::string_view> lines;
  for (size_t start = 0; start < text.size();) {
    const size_t end = text.find('\n', start);
    lines.push_back(text.substr(start, end - start));
    start = end + 1;
  }

  auto at = [](size_t i) { return "line " + std::to_string(i + 1) + ": "; };
  int nr_class = -1, total_sv = -1;
  std::vector<int> nr_sv;
  std::set<std::string> seen;
  size_t i = 0;
  bool sv_line_found = false;
  for (; i < lines.size() && !sv_line_found; ++i) {
    const auto t = split_tokens(lines[i]);
    if (t.empty()) throw Error(at(i) + "empty line in the header");
    const std::string key(t[0]);
    const size_t n_values = t.size() - 1;
    if (!seen.insert(key).second) throw Error(at(i) + key + " appears twice");
    if (key != "SV" && key != "svm_type" && key != "kernel_type" && key != "gamma" && key != "nr_class" &&
        key != "total_sv" && nr_class < 0)
      throw Error(at(i) + key + " comes before nr_class");
    // 64-bit: nr_class may be up to the grid's cell count (a million), whose square overflows an int.
    const long long pairs = static_cast<long long>(nr_class) * (nr_class - 1) / 2;

    if (key == "SV") {
      if (n_values != 0) throw Error(at(i) + "text after SV");
      sv_line_found = true;
    } else if (key == "svm_type") {
      if (n_values != 1 || t[1] != "c_svc")
        throw Error(at(i) + "svm_type " + snippet(n_values ? t[1] : "") + "; sasl models are c_svc");
    } else if (key == "kernel_type") {
      if (n_values != 1 || t[1] != "rbf")
        throw Error(at(i) + "kernel_type " + snippet(n_values ? t[1] : "") + "; sasl models are rbf");
    } else if (key == "gamma") {
      double g;
      if (n_values != 1 || !parse_number(t[1], g) || g < 0) throw Error(at(i) + "bad gamma");
    } else if (key == "nr_class") {
      if (n_values != 1 || !parse_integer(t[1], nr_class) || nr_class < 1 || nr_class > cell_count)
        throw Error(at(i) + "nr_class must be 1.." + std::to_string(cell_count) + " (the grid's cells)");
    } else if (key == "total_sv") {
      if (n_values != 1 || !parse_integer(t[1], total_sv) || total_sv < 0) throw Error(at(i) + "bad total_sv");
    } else if (key == "rho" || key == "probA" || key == "probB") {
      double v;
      if (n_values != static_cast<size_t>(pairs))
        throw Error(at(i) + key + " needs " + std::to_string(pairs) + " values for " + std::to_string(nr_class) +
                    " classes, has " + std::to_string(n_values));
      for (size_t k = 1; k < t.size(); ++k)
        if (!parse_number(t[k], v)) throw Error(at(i) + "bad number " + snippet(t[k]) + " in " + key);
    } else if (key == "label") {
      if (n_values != static_cast<size_t>(nr_class)) throw Error(at(i) + "label needs one value per class");
      std::set<int> labels;
      for (size_t k = 1; k < t.size(); ++k) {
        int label;
        if (!parse_integer(t[k], label) || label < 1 || label > cell_count)
          throw Error(at(i) + "class label " + snippet(t[k]) + " is not a cell 1.." + std::to_string(cell_count));
        if (!labels.insert(label).second) throw Error(at(i) + "class label " + snippet(t[k]) + " appears twice");
      }
    } else if (key == "nr_sv") {
      if (n_values != static_cast<size_t>(nr_class)) throw Error(at(i) + "nr_sv needs one value per class");
      for (size_t k = 1; k < t.size(); ++k) {
        int count;
        if (!parse_integer(t[k], count) || count < 0) throw Error(at(i) + "bad nr_sv " + snippet(t[k]));
        nr_sv.push_back(count);
      }
    } else {
      throw Error(at(i) + "unknown header entry " + snippet(key));
    }
  }
  if (!sv_line_found) throw Error("no SV line (truncated)");
  for (const char* required : {"svm_type", "kernel_type", "gamma", "nr_class", "total_sv", "rho", "label", "nr_sv"})
    if (!seen.count(required)) throw Error(std::string("no ") + required + " line");
  if (seen.count("probA") != seen.count("probB")) throw Error("only one of probA and probB");
  long sum_sv = 0;
  for (int c : nr_sv) sum_sv += c;
  if (sum_sv != total_sv) throw Error("nr_sv adds up to " + std::to_string(sum_sv) + ", total_sv says " + std::to_string(total_sv));
  if (nr_class == 1 && total_sv != 0) throw Error("a one-class model cannot have support vectors");
  const size_t sv_lines = lines.size() - i;
  if (sv_lines != static_cast<size_t>(total_sv))
    throw Error(std::to_string(sv_lines) + " support vector lines, total_sv says " + std::to_string(total_sv));

  const size_t coefficients = static_cast<size_t>(nr_class - 1);
  for (; i < lines.size(); ++i) {
    const auto t = split_tokens(lines[i]);
    if (t.size() < coefficients) throw Error(at(i) + "support vector has too few coefficients");
    double v;
    for (size_t k = 0; k < coefficients; ++k)
      if (!parse_number(t[k], v)) throw Error(at(i) + "bad coefficient " + snippet(t[k]));
    int previous = 0;
    for (size_t k = coefficients; k < t.size(); ++k) {
      const size_t colon = t[k].find(':');
      int index;
      if (colon == std::string_view::npos || !parse_integer(t[k].substr(0, colon), index) ||
          !parse_number(t[k].substr(colon + 1), v))
        throw Error(at(i) + "bad feature " + snippet(t[k]));
      if (index < 1 || index > feature_size)
        throw Error(at(i) + "feature index " + std::to_string(index) + " is outside the model's 1.." +
                    std::to_string(feature_size) + " features");
      if (index <= previous) throw Error(at(i) + "feature indices are not increasing");
      previous = index;
    }
  }
}

// svm_load_model's result, built from text that check_libsvm_text accepted: the same numbers
// (from_chars rounds as strtod does) in libsvm's own layout (malloc'd arrays, the support vectors'
// nodes in one block, free_sv = 1), so svm_free_and_destroy_model frees it. libsvm's reader spent
// most of a big model's load in strtok and strtod, and needs the lock above (it switches the
// locale and reads through a static buffer); this needs none, so both wrists load at once.
svm_model* svm_from_checked_text(std::string_view text) {
  struct Destroy {
    void operator()(svm_model* m) const { svm_free_and_destroy_model(&m); }
  };
  auto allocate = [](size_t count, size_t size) {
    void* p = std::calloc(count ? count : 1, size);
    if (!p) throw std::bad_alloc();
    return p;
  };
  std::unique_ptr<svm_model, Destroy> owner(static_cast<svm_model*>(allocate(1, sizeof(svm_model))));
  svm_model& m = *owner;
  m.param.svm_type = C_SVC;  // checked: c_svc, rbf
  m.param.kernel_type = RBF;

  size_t pos = 0;
  auto next_line = [&]() {
    const size_t end = text.find('\n', pos);
    const std::string_view line = text.substr(pos, end - pos);
    pos = end + 1;
    return line;
  };
  // The text was checked, so every token parses.
  auto number = [](std::string_view token) {
    double v = 0;
    parse_number(token, v);
    return v;
  };
  auto integer = [](std::string_view token) {
    int v = 0;
    parse_integer(token, v);
    return v;
  };
  auto doubles = [&](const std::vector<std::string_view>& t) {
    auto* out = static_cast<double*>(allocate(t.size() - 1, sizeof(double)));
    for (size_t k = 1; k < t.size(); ++k) out[k - 1] = number(t[k]);
    return out;
  };
  auto ints = [&](const std::vector<std::string_view>& t) {
    auto* out = static_cast<int*>(allocate(t.size() - 1, sizeof(int)));
    for (size_t k = 1; k < t.size(); ++k) out[k - 1] = integer(t[k]);
    return out;
  };
  for (;;) {
    const auto t = split_tokens(next_line());
    if (t[0] == "SV") break;
    if (t[0] == "gamma") m.param.gamma = number(t[1]);
    else if (t[0] == "nr_class") m.nr_class = integer(t[1]);
    else if (t[0] == "total_sv") m.l = integer(t[1]);
    else if (t[0] == "rho") m.rho = doubles(t);
    else if (t[0] == "probA") m.probA = doubles(t);
    else if (t[0] == "probB") m.probB = doubles(t);
    else if (t[0] == "label") m.label = ints(t);
    else if (t[0] == "nr_sv") m.nSV = ints(t);
  }

  const int coefficients = m.nr_class - 1;
  const size_t vectors = static_cast<size_t>(m.l);
  m.sv_coef = static_cast<double**>(allocate(static_cast<size_t>(coefficients), sizeof(double*)));
  for (int k = 0; k < coefficients; ++k) m.sv_coef[k] = static_cast<double*>(allocate(vectors, sizeof(double)));
  m.SV = static_cast<svm_node**>(allocate(vectors, sizeof(svm_node*)));
  m.free_sv = 1;
  if (vectors == 0) return owner.release();  // libsvm frees SV[0] only when there are vectors
  // One node per feature (each has one colon) and a terminator per vector, as libsvm counts them.
  const size_t nodes = static_cast<size_t>(std::count(text.begin() + static_cast<std::ptrdiff_t>(pos), text.end(), ':')) + vectors;
  auto* node = static_cast<svm_node*>(allocate(nodes, sizeof(svm_node)));
  m.SV[0] = node;  // owned from here on (freed through SV[0])
  for (size_t s = 0; s < vectors; ++s) {
    const auto t = split_tokens(next_line());
    m.SV[s] = node;
    for (int k = 0; k < coefficients; ++k) m.sv_coef[k][s] = number(t[static_cast<size_t>(k)]);
    for (size_t k = static_cast<size_t>(coefficients); k < t.size(); ++k, ++node) {
      const size_t colon = t[k].find(':');
      node->index = integer(t[k].substr(0, colon));
      node->value = number(t[k].substr(colon + 1));
    }
    (node++)->index = -1;
  }
  return owner.release();
}

// Loads one section; the checks after loading repeat what matters for predict() through libsvm's
// own accessors, so that a libsvm which parses differently cannot slip past.
std::unique_ptr<SvmHandle> load_section(std::string_view text, const char* name, int feature_size, int cell_count) {
  std::unique_ptr<SvmHandle> handle;
  try {
    check_libsvm_text(text, feature_size, cell_count);
    handle = std::make_unique<SvmHandle>(svm_from_checked_text(text));
  } catch (const Error& e) {
    throw Error(std::string(name) + " section: " + e.what());
  } catch (const std::bad_alloc&) {
    throw Error(std::string(name) + " section: not enough memory for its " + std::to_string(text.size()) + " bytes");
  }
  const svm_model* m = handle->get();
  if (!m) throw Error(std::string("libsvm could not read the ") + name + " section");
  if (svm_get_svm_type(m) != C_SVC) throw Error(std::string(name) + " section: not a C-SVC model");
  const int k = svm_get_nr_class(m);
  if (k < 1 || k > cell_count) throw Error(std::string(name) + " section: " + std::to_string(k) + " classes");
  std::vector<int> labels(static_cast<size_t>(k));
  svm_get_labels(m, labels.data());
  for (int label : labels)
    if (label < 1 || label > cell_count)
      throw Error(std::string(name) + " section: class label " + std::to_string(label) + " outside the grid's 1.." +
                  std::to_string(cell_count));
  return handle;
}

// A model file may be gzip-compressed (sasl train --compress): about a quarter of the text's size.
bool is_gzip(std::string_view data) {
  return data.size() >= 2 && static_cast<unsigned char>(data[0]) == 0x1f && static_cast<unsigned char>(data[1]) == 0x8b;
}

// Bounded, so that a small damaged or hostile file cannot ask for unbounded memory.
constexpr size_t kMaxModelTextBytes = size_t(4) << 30;

// zlib's stream state, ended however the function using it leaves.
struct Inflater {
  z_stream zs{};
  Inflater() {
    if (inflateInit2(&zs, 16 + MAX_WBITS) != Z_OK) throw Error("cannot start gzip decompression");
  }
  ~Inflater() { inflateEnd(&zs); }
};
struct Deflater {
  z_stream zs{};
  Deflater() {
    if (deflateInit2(&zs, 6, Z_DEFLATED, 16 + MAX_WBITS, 8, Z_DEFAULT_STRATEGY) != Z_OK)
      throw Error("cannot start gzip compression");
  }
  ~Deflater() { deflateEnd(&zs); }
};

std::string gunzip_model(std::string_view data) {
  Inflater z;
  z.zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
  z.zs.avail_in = static_cast<uInt>(std::min<size_t>(data.size(), UINT_MAX));
  std::string out;
  char buf[1 << 16];
  for (;;) {
    z.zs.next_out = reinterpret_cast<Bytef*>(buf);
    z.zs.avail_out = sizeof buf;
    const int rc = inflate(&z.zs, Z_NO_FLUSH);
    out.append(buf, sizeof buf - z.zs.avail_out);
    if (out.size() > kMaxModelTextBytes)
      throw Error("the compressed model expands to more than " + std::to_string(kMaxModelTextBytes >> 20) + " MB");
    if (rc == Z_STREAM_END) {
      if (z.zs.avail_in == 0) return out;
      inflateReset(&z.zs);  // gzip allows several members one after the other
    } else if (rc == Z_BUF_ERROR && z.zs.avail_in == 0) {
      throw Error("the compressed model is cut short (the gzip data ends early)");
    } else if (rc != Z_OK) {
      throw Error(std::string("the compressed model is damaged (gzip: ") +
                  (z.zs.msg ? z.zs.msg : "error " + std::to_string(rc)) + ")");
    }
  }
}

std::string gzip_text(const std::string& text, const std::string& path) {
  if (text.size() > UINT_MAX) throw Error("cannot save model '" + path + "' compressed: over 4 GB of text");
  Deflater z;
  std::string out(deflateBound(&z.zs, static_cast<uLong>(text.size())), '\0');
  z.zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(text.data()));
  z.zs.avail_in = static_cast<uInt>(text.size());
  z.zs.next_out = reinterpret_cast<Bytef*>(out.data());
  z.zs.avail_out = static_cast<uInt>(out.size());
  if (deflate(&z.zs, Z_FINISH) != Z_STREAM_END) throw Error("gzip compression failed");
  out.resize(z.zs.total_out);
  return out;
}

std::string read_whole_file(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw Error("model file '" + path + "' is a folder");
  if (std::filesystem::exists(path, ec)) check_input_file(path, "model file", std::uintmax_t(4) << 30);
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw Error("cannot open model file '" + path + "': " + std::strerror(errno));
  std::string data;
  char buf[1 << 16];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) data.append(buf, n);
  const bool failed = std::ferror(f);
  std::fclose(f);
  if (failed) throw Error("cannot read model file '" + path + "'");
  return data;
}

// ---------------------------------------------------------------------------------------------
// Header values.

void write_svm_params(std::string& out, const char* prefix, const SvmParams& p) {
  const std::string k = prefix;
  out += k + ".C=" + format_number(p.C) + "\n";
  out += k + ".gamma=" + format_number(p.gamma) + "\n";
  out += k + ".probability=" + (p.probability ? "true" : "false") + "\n";
  out += k + ".cache_mb=" + format_number(p.cache_mb) + "\n";
  out += k + ".eps=" + format_number(p.eps) + "\n";
  out += k + ".shrinking=" + (p.shrinking ? "true" : "false") + "\n";
}

// Takes the header entries one by one, so that anything left over is reported as unknown.
class HeaderValues {
 public:
  explicit HeaderValues(std::map<std::string, std::string> values) : values_(std::move(values)) {}

  bool has(const std::string& key) const { return values_.count(key) > 0; }

  std::string take(const std::string& key) {
    const auto it = values_.find(key);
    if (it == values_.end()) throw Error("no " + key + "= line");
    std::string v = it->second;
    values_.erase(it);
    return v;
  }
  double take_number(const std::string& key) {
    double v;
    const std::string text = take(key);
    if (!parse_number(text, v)) throw Error(key + ": " + snippet(text) + " is not a number");
    return v;
  }
  int take_int(const std::string& key) {
    int v;
    const std::string text = take(key);
    if (!parse_integer(text, v)) throw Error(key + ": " + snippet(text) + " is not an integer");
    return v;
  }
  bool take_bool(const std::string& key) {
    const std::string text = take(key);
    if (text == "true") return true;
    if (text == "false") return false;
    throw Error(key + ": " + snippet(text) + " is not true/false");
  }
  // Entries under "prefix." with the prefix removed.
  std::map<std::string, std::string> take_group(const std::string& prefix) {
    std::map<std::string, std::string> group;
    for (auto it = values_.begin(); it != values_.end();) {
      if (it->first.compare(0, prefix.size(), prefix) == 0) {
        group[it->first.substr(prefix.size())] = it->second;
        it = values_.erase(it);
      } else {
        ++it;
      }
    }
    return group;
  }
  void expect_empty() const {
    if (!values_.empty()) throw Error("unknown entry " + snippet(values_.begin()->first));
  }

 private:
  std::map<std::string, std::string> values_;
};

SvmParams take_svm_params(HeaderValues& h, const std::string& prefix) {
  SvmParams p;
  p.C = h.take_number(prefix + ".C");
  p.gamma = h.take_number(prefix + ".gamma");
  p.probability = h.take_bool(prefix + ".probability");
  p.cache_mb = h.take_number(prefix + ".cache_mb");
  p.eps = h.take_number(prefix + ".eps");
  p.shrinking = h.take_bool(prefix + ".shrinking");
  return p;
}

// Reads the file's layout: magic and version, key=value lines, then the two SVM sections.
struct ModelFileParts {
  std::map<std::string, std::string> header;
  std::string_view right_svm, left_svm;
  std::string_view signer;  // empty: not calibrated to a signer
  bool has_signer = false;
};

ModelFileParts split_model_file(std::string_view data) {
  if (data.empty()) throw Error("empty file");
  size_t pos = 0;
  auto next_line = [&](std::string_view& line) {
    if (pos >= data.size()) return false;
    size_t end = data.find('\n', pos);
    if (end == std::string_view::npos) end = data.size();
    line = data.substr(pos, end - pos);
    pos = end + 1;
    return true;
  };

  const std::string_view magic = "SASLMODEL ";
  std::string_view line;
  next_line(line);
  if (line.substr(0, magic.size()) != magic) {
    const bool plain_libsvm = line.substr(0, 9) == "svm_type ";
    throw Error(std::string("not a sasl model (it does not start with 'SASLMODEL')") +
                (plain_libsvm ? "; it looks like a plain libsvm model, which lacks the second wrist and the settings" : ""));
  }
  int version;
  if (!parse_integer(line.substr(magic.size()), version)) throw Error("bad first line " + snippet(line));
  if (version != kModelFormatVersion)
    throw Error("format version " + std::to_string(version) + ", but this build reads version " +
                std::to_string(kModelFormatVersion) +
                (version > kModelFormatVersion ? " (the model is from a newer sasl)" : " (retrain the model)"));

  ModelFileParts parts;
  auto read_section = [&](const char* name, std::string_view& section) {
    const std::string prefix = std::string(name) + " ";
    if (line.substr(0, prefix.size()) != prefix) throw Error("no " + std::string(name) + " section (truncated)");
    unsigned long long size;
    if (!parse_integer(line.substr(prefix.size()), size)) throw Error("bad section line " + snippet(line));
    // The size line is the file's last, without its newline: pos is past the end, where substr throws.
    if (pos > data.size()) throw Error(std::string(name) + " section is truncated (the file ends in its size line)");
    if (size > data.size() - std::min(pos, data.size()))
      throw Error(std::string(name) + " section is truncated (" + std::to_string(size) + " bytes announced, " +
                  std::to_string(data.size() - std::min(pos, data.size())) + " left in the file)");
    section = data.substr(pos, size);
    pos += size;
  };

  int line_number = 1;
  bool more = next_line(line);
  for (; more && line.substr(0, 10) != "right_svm "; more = next_line(line)) {
    ++line_number;
    if (pos > data.size())  // the last line, without its newline: cut off there
      throw Error("the file ends in header line " + std::to_string(line_number) + " (truncated)");
    const size_t eq = line.find('=');
    if (eq == std::string_view::npos || eq == 0)
      throw Error("line " + std::to_string(line_number) + ": expected key=value, found " + snippet(line));
    const std::string key(line.substr(0, eq));
    if (!parts.header.emplace(key, unescape(line.substr(eq + 1))).second)
      throw Error("line " + std::to_string(line_number) + ": " + key + " appears twice");
  }
  if (!more) throw Error("no right_svm section (truncated)");
  read_section("right_svm", parts.right_svm);
  if (!next_line(line)) throw Error("no left_svm section (truncated)");
  read_section("left_svm", parts.left_svm);
  if (pos < data.size()) {
    next_line(line);
    if (line.substr(0, 7) != "signer ") throw Error("unexpected data after the left_svm section");
    read_section("signer", parts.signer);
    parts.has_signer = true;
    if (pos < data.size()) throw Error("unexpected data after the signer section");
  }
  return parts;
}

void predict_wrist(const svm_model* m, const svm_node* x, bool with_probabilities, int cell_count, int& cell,
                   float& conf, std::vector<double>& probabilities) {
  if (with_probabilities && svm_check_probability_model(m)) {
    const int k = svm_get_nr_class(m);
    std::vector<int> labels(static_cast<size_t>(k));
    std::vector<double> p(static_cast<size_t>(k));
    svm_get_labels(m, labels.data());
    const long label = std::lround(svm_predict_probability(m, x, p.data()));
    set_wrist_result(label, p.data(), labels.data(), k, cell_count, cell, conf, probabilities);
  } else {
    set_wrist_result(std::lround(svm_predict(m, x)), nullptr, nullptr, 0, cell_count, cell, conf, probabilities);
  }
}

}  // namespace

void set_wrist_result(long label, const double* class_probabilities, const int* labels, int nr_class, int cell_count,
                      int& cell, float& conf, std::vector<double>& prob) {
  auto checked = [cell_count](long c) {
    if (c < 1 || c > cell_count)
      throw Error("the model predicts cell " + std::to_string(c) + ", outside its grid's 1.." + std::to_string(cell_count));
    return static_cast<int>(c);
  };
  cell = checked(label);
  if (!class_probabilities) {
    conf = 0;
    prob.clear();
    return;
  }
  prob.assign(static_cast<size_t>(cell_count), 0.0);
  for (int j = 0; j < nr_class; ++j) prob[static_cast<size_t>(checked(labels[j]) - 1)] = class_probabilities[j];
  conf = static_cast<float>(prob[static_cast<size_t>(cell - 1)]);
}

// ---------------------------------------------------------------------------------------------

WristModel::WristModel() = default;
WristModel::~WristModel() = default;
WristModel::WristModel(WristModel&&) noexcept = default;
WristModel& WristModel::operator=(WristModel&&) noexcept = default;

void WristModel::set_svms(std::unique_ptr<SvmHandle> right, std::unique_ptr<SvmHandle> left) {
  right_ = std::move(right);
  left_ = std::move(left);
}

const svm_model* WristModel::right() const { return right_ ? right_->get() : nullptr; }
const svm_model* WristModel::left() const { return left_ ? left_->get() : nullptr; }
int WristModel::support_vectors_right() const { return right() ? svm_get_nr_sv(right()) : 0; }
int WristModel::support_vectors_left() const { return left() ? svm_get_nr_sv(left()) : 0; }
bool WristModel::has_probabilities() const {
  return right() && left() && svm_check_probability_model(right()) && svm_check_probability_model(left());
}

void WristModel::save(const std::string& path, bool compressed) const {
  if (!right() || !left()) throw Error("cannot save model '" + path + "': it has no trained SVMs");
  std::string out = "SASLMODEL " + std::to_string(kModelFormatVersion) + "\n";
  for (const auto& [key, value] : to_map(extraction))
    if (key != "preset") out += "extraction." + key + "=" + escape(value) + "\n";  // preset= has its own line
  out += "grid.cols=" + std::to_string(grid.cols) + "\n";
  out += "grid.rows=" + std::to_string(grid.rows) + "\n";
  out += "grid.cell_per_face=" + format_number(grid.cell_per_face) + "\n";
  out += "grid.origin_left=" + format_number(grid.origin_left) + "\n";
  out += "grid.origin_up=" + format_number(grid.origin_up) + "\n";
  write_svm_params(out, "svm_right", svm_right);
  write_svm_params(out, "svm_left", svm_left);
  out += "info=" + escape(info) + "\n";
  out += std::string("preset=") + preset_name(extraction.preset) + "\n";
  if (!signer.empty()) {
    out += "signer.exemplars=" + std::to_string(signer.count()) + "\n";
    out += "signer.k=" + std::to_string(signer.k) + "\n";
    out += "signer.neighbour_vote=" + format_number(signer.neighbour_vote) + "\n";
    out += "signer.prior=" + format_number(signer.prior) + "\n";
    out += "signer.scale_right=" + format_number(signer.scale_right) + "\n";
    out += "signer.scale_left=" + format_number(signer.scale_left) + "\n";
  }
  const std::string right_text = svm_to_text(right()), left_text = svm_to_text(left());
  out += "right_svm " + std::to_string(right_text.size()) + "\n" + right_text;
  out += "left_svm " + std::to_string(left_text.size()) + "\n" + left_text;
  if (!signer.empty()) {
    const std::string signer_text = signer.to_text();
    out += "signer " + std::to_string(signer_text.size()) + "\n" + signer_text;
  }
  write_file_atomically(path, compressed ? gzip_text(out, path) : out, "model file");
}

WristModel WristModel::load(const std::string& path) { return load_from_memory(read_whole_file(path), path); }

WristModel WristModel::load_from_memory(std::string_view file_data, const std::string& path) {
  try {
    const bool packed = is_gzip(file_data);
    const std::string inflated = packed ? gunzip_model(file_data) : std::string();
    const std::string_view data = packed ? std::string_view(inflated) : file_data;
    const ModelFileParts parts = split_model_file(data);
    HeaderValues h(parts.header);
    WristModel m;
    const Preset preset = parse_preset(h.take("preset"));
    m.extraction = from_map(preset, h.take_group("extraction."));
    m.extraction.preset = preset;
    m.grid.cols = h.take_int("grid.cols");
    m.grid.rows = h.take_int("grid.rows");
    m.grid.cell_per_face = h.take_number("grid.cell_per_face");
    m.grid.origin_left = h.take_number("grid.origin_left");
    m.grid.origin_up = h.take_number("grid.origin_up");
    if (m.grid.cols < 1 || m.grid.rows < 1 || m.grid.cols > 1000 || m.grid.rows > 1000 || !(m.grid.cell_per_face > 0))
      throw Error("invalid grid " + std::to_string(m.grid.cols) + "x" + std::to_string(m.grid.rows));
    m.svm_right = take_svm_params(h, "svm_right");
    m.svm_left = take_svm_params(h, "svm_left");
    m.info = h.has("info") ? h.take("info") : "";
    const bool calibrated = h.has("signer.exemplars");
    int exemplars = 0;
    SignerExemplars signer;
    if (calibrated) {
      exemplars = h.take_int("signer.exemplars");
      signer.k = h.take_int("signer.k");
      signer.neighbour_vote = h.take_number("signer.neighbour_vote");
      signer.prior = h.take_number("signer.prior");
      signer.scale_right = h.take_number("signer.scale_right");
      signer.scale_left = h.take_number("signer.scale_left");
      if (exemplars < 1 || signer.k < 1 || !(signer.prior >= 0) || !(signer.neighbour_vote >= 0) ||
          !(signer.scale_right > 0) || !(signer.scale_left > 0) || !std::isfinite(signer.prior) ||
          !std::isfinite(signer.neighbour_vote) || !std::isfinite(signer.scale_right) || !std::isfinite(signer.scale_left))
        throw Error("invalid signer settings");
    }
    h.expect_empty();
    if (calibrated != parts.has_signer)
      throw Error(calibrated ? "no signer section (truncated)" : "a signer section without signer settings");
    if (m.feature_size() < 1) throw Error("no features (feature_width x feature_height is 0)");
    if (calibrated) {
      SignerExemplars read = SignerExemplars::from_text(parts.signer, m.feature_size(), m.grid.cell_count());
      if (read.count() != exemplars)
        throw Error("signer section: " + std::to_string(read.count()) + " exemplars, the header says " +
                    std::to_string(exemplars));
      read.k = signer.k, read.neighbour_vote = signer.neighbour_vote, read.prior = signer.prior;
      read.scale_right = signer.scale_right, read.scale_left = signer.scale_left;
      m.signer = std::move(read);
    }
    // The wrists' sections are independent: read them at once (a big model takes seconds).
    const int features = m.feature_size(), cells = m.grid.cell_count();
    auto load_left = [&parts, features, cells] { return load_section(parts.left_svm, "left_svm", features, cells); };
    std::future<std::unique_ptr<SvmHandle>> left;
    try {
      left = std::async(std::launch::async, load_left);
    } catch (const std::system_error&) {  // no thread to be had: one after the other
      left = std::async(std::launch::deferred, load_left);
    }
    m.right_ = load_section(parts.right_svm, "right_svm", features, cells);
    m.left_ = left.get();
    return m;
  } catch (const Error& e) {
    throw Error("model file '" + path + "': " + e.what());
  }
}

WristPrediction WristModel::predict(const std::vector<float>& features, bool with_probabilities) const {
  if (!right() || !left()) throw Error("predict: the model has no trained SVMs");
  if (features.size() != static_cast<size_t>(feature_size()))
    throw Error("predict: " + std::to_string(features.size()) + " features, the model expects " +
                std::to_string(extraction.feature_width) + "x" + std::to_string(extraction.feature_height) + " = " +
                std::to_string(feature_size()));
  // libsvm's sparse vector: 1-based indices, zeros left out, terminated by index -1.
  std::vector<svm_node> x;
  x.reserve(features.size() + 1);
  for (size_t i = 0; i < features.size(); ++i)
    if (features[i] != 0) x.push_back({static_cast<int>(i) + 1, features[i]});
  x.push_back({-1, 0});

  WristPrediction p;
  predict_wrist(right(), x.data(), with_probabilities, grid.cell_count(), p.right_cell, p.right_conf, p.right_prob);
  predict_wrist(left(), x.data(), with_probabilities, grid.cell_count(), p.left_cell, p.left_conf, p.left_prob);
  signer.apply(features.data(), grid, p);
  return p;
}

std::string svm_model_to_text(const svm_model* model) { return svm_to_text(model); }
svm_model* svm_model_from_text(std::string_view text) { return svm_from_text(text); }
svm_model* svm_model_from_checked_text(std::string_view text, int feature_size, int cell_count) {
  check_libsvm_text(text, feature_size, cell_count);
  return svm_from_checked_text(text);
}

}  // namespace sasl

// ---------------------------------------------------------------------------------------------
// The host classifiers: libsvm row by row (the baseline), and the batched one (batched_svm.cpp)

namespace sasl {

namespace {

class LibsvmClassifier final : public Classifier {
 public:
  explicit LibsvmClassifier(const WristModel& model) : model_(model) {}
  std::string name() const override { return "libsvm (CPU)"; }
  std::vector<WristPrediction> predict(const float* features, int n, bool with_probabilities) override {
    if (n < 0 || (n > 0 && !features)) throw Error("predict: no features");
    const size_t dim = static_cast<size_t>(model_.feature_size());
    std::vector<WristPrediction> out;
    out.reserve(static_cast<size_t>(n));
    std::vector<float> row(dim);
    for (int r = 0; r < n; ++r) {
      const float* f = features + static_cast<size_t>(r) * dim;
      row.assign(f, f + dim);
      out.push_back(model_.predict(row, with_probabilities));
    }
    return out;
  }

 private:
  const WristModel& model_;
};

}  // namespace

std::unique_ptr<Classifier> make_libsvm_classifier(const WristModel& model) {
  return std::make_unique<LibsvmClassifier>(model);
}

std::unique_ptr<Classifier> make_cpu_classifier(const WristModel& model) { return make_batched_classifier(model); }

}  // namespace sasl
