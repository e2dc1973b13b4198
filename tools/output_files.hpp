#pragma once
// Output files that never leave partial results behind.
//
// OutputDir creates the directory if needed and, unless keep() is called, removes it again on
// destruction when it created it. AtomicFile writes to NAME.partial and renames to NAME on
// commit(); destroyed uncommitted, it removes the partial file.
// CsvWriter writes numeric rows with the shortest round-trip representation of each double
// (std::to_chars). NpyWriter writes them as binary: a NumPy .npy structured array.
// GzipWriter compresses what is written through it into an AtomicFile (gzip, RFC 1952).

#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace hydroarm::tools {

class OutputDir {
 public:
  explicit OutputDir(const std::filesystem::path& dir);  // throws std::runtime_error
  ~OutputDir();
  OutputDir(const OutputDir&) = delete;
  OutputDir& operator=(const OutputDir&) = delete;
  void keep() { keep_ = true; }
  const std::filesystem::path& path() const { return dir_; }

 private:
  std::filesystem::path dir_;
  bool created_ = false;
  bool keep_ = false;
};

class AtomicFile {
 public:
  explicit AtomicFile(std::filesystem::path final_path);  // throws std::runtime_error
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  std::FILE* get() { return f_; }
  void write(std::string_view s);
  void write_at(long offset, std::string_view s);  // overwrite in place, then back to the end
  void commit();  // flush, close, rename; throws on I/O error

 private:
  std::filesystem::path final_, partial_;
  std::FILE* f_ = nullptr;
};

// gzip through an AtomicFile: a sweep's kept samples (samples.csv: ~2.2x smaller at level 1).
class GzipWriter {
 public:
  GzipWriter(AtomicFile& file, int level);  // zlib level 1 (fast) .. 9 (small)
  ~GzipWriter();
  GzipWriter(const GzipWriter&) = delete;
  GzipWriter& operator=(const GzipWriter&) = delete;
  void write(std::string_view s);
  void finish();  // the gzip trailer; then commit the file

 private:
  struct Stream;
  void deflate_into_file(int flush);
  AtomicFile& file_;
  std::unique_ptr<Stream> z_;
};

class CsvWriter {
 public:
  using Out = std::function<void(std::string_view)>;
  CsvWriter(AtomicFile& file, const std::vector<std::string>& columns);
  CsvWriter(Out out, const std::vector<std::string>& columns);
  void row(std::span<const double> values);  // must match the column count
  std::size_t columns() const { return n_; }

 private:
  Out out_;
  std::size_t n_;
  std::string buf_;
};

// Samples as binary, exact and ~10x cheaper to write than CSV: NumPy's .npy format 1.0
// (numpy.org/doc/stable/reference/generated/numpy.lib.format.html), a 1-D structured array with
// one little-endian float64 field per column, so `np.load("samples.npy")["q1_rad"]` is a
// column. Rows are raw doubles (8 bytes per value); the row count, known only at the end, is
// patched into the header by finish(), which keeps room for 20 digits.
class NpyWriter {
 public:
  NpyWriter(AtomicFile& file, const std::vector<std::string>& columns);  // names without quotes or backslashes
  void row(std::span<const double> values);  // must match the column count
  void finish();  // the header with the row count; then commit the file
  std::uint64_t rows() const { return rows_; }

 private:
  std::string header(std::uint64_t rows) const;
  AtomicFile& file_;
  std::vector<std::string> columns_;
  std::size_t header_size_ = 0;
  std::uint64_t rows_ = 0;
};

}  // namespace hydroarm::tools
