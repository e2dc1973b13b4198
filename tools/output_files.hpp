#pragma once
// Output files that never leave partial results behind.
//
// OutputDir creates the directory if needed and, unless keep() is called, removes it again on
// destruction when it created it. AtomicFile writes to NAME.partial and renames to NAME on
// commit(); destroyed uncommitted, it removes the partial file.
// CsvWriter writes numeric rows with the shortest round-trip representation of each double.
// GzipWriter compresses what is written through it into an AtomicFile (gzip, RFC 1952).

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

}  // namespace hydroarm::tools
