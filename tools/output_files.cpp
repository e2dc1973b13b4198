#include "tools/output_files.hpp"

#include <bit>
#include <charconv>
#include <limits>
#include <cstring>
#include <stdexcept>
#include <system_error>

#include <zlib.h>

namespace hydroarm::tools {

namespace fs = std::filesystem;

namespace {
constexpr std::size_t kFileBufferBytes = 256 * 1024;  // AtomicFile's stdio buffer
}  // namespace

OutputDir::OutputDir(const fs::path& dir) : dir_(dir) {
  std::error_code ec;
  if (fs::exists(dir_, ec)) {
    if (!fs::is_directory(dir_, ec)) throw std::runtime_error(dir_.string() + ": exists and is not a directory");
    return;
  }
  created_ = fs::create_directories(dir_, ec);
  if (ec) throw std::runtime_error(dir_.string() + ": cannot create directory: " + ec.message());
}

OutputDir::~OutputDir() {
  if (created_ && !keep_) {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
}

AtomicFile::AtomicFile(fs::path final_path) : final_(std::move(final_path)) {
  partial_ = final_;
  partial_ += ".partial";
  f_ = std::fopen(partial_.c_str(), "wb");
  if (!f_) throw std::runtime_error(partial_.string() + ": cannot open for writing: " + std::strerror(errno));
  // stdio's default 4 KiB buffer made a write(2) every ~11 rows of samples.npy.
  std::setvbuf(f_, nullptr, _IOFBF, kFileBufferBytes);
}

AtomicFile::~AtomicFile() {
  if (f_) {
    std::fclose(f_);
    std::error_code ec;
    fs::remove(partial_, ec);
  }
}

void AtomicFile::write(std::string_view s) {
  if (std::fwrite(s.data(), 1, s.size(), f_) != s.size())
    throw std::runtime_error(partial_.string() + ": write failed: " + std::strerror(errno));
}

void AtomicFile::write_at(long offset, std::string_view s) {
  if (std::fseek(f_, offset, SEEK_SET) != 0) throw std::runtime_error(partial_.string() + ": seek failed: " + std::strerror(errno));
  write(s);
  if (std::fseek(f_, 0, SEEK_END) != 0) throw std::runtime_error(partial_.string() + ": seek failed: " + std::strerror(errno));
}

void AtomicFile::commit() {
  const bool ok = std::fflush(f_) == 0;
  const bool closed = std::fclose(f_) == 0;
  f_ = nullptr;
  std::error_code ec;
  if (!ok || !closed) {
    fs::remove(partial_, ec);
    throw std::runtime_error(final_.string() + ": write failed");
  }
  fs::rename(partial_, final_, ec);
  if (ec) {
    const std::string why = ec.message();  // before remove() reuses ec
    fs::remove(partial_, ec);
    throw std::runtime_error(final_.string() + ": cannot rename into place: " + why);
  }
}

namespace {
constexpr int kGzipWindowBits = 15 + 16;  // zlib: a 32 KiB window, +16 for the gzip wrapper
constexpr int kZlibMemLevel = 8;          // zlib's default
constexpr std::size_t kGzipBuffer = 64 * 1024;
}  // namespace

struct GzipWriter::Stream {
  z_stream s{};
  std::vector<unsigned char> out = std::vector<unsigned char>(kGzipBuffer);
};

GzipWriter::GzipWriter(AtomicFile& file, int level) : file_(file), z_(std::make_unique<Stream>()) {
  if (deflateInit2(&z_->s, level, Z_DEFLATED, kGzipWindowBits, kZlibMemLevel, Z_DEFAULT_STRATEGY) != Z_OK)
    throw std::runtime_error("gzip: deflateInit2 failed");
}

GzipWriter::~GzipWriter() { deflateEnd(&z_->s); }

void GzipWriter::deflate_into_file(int flush) {
  do {
    z_->s.next_out = z_->out.data();
    z_->s.avail_out = static_cast<uInt>(z_->out.size());
    const int r = deflate(&z_->s, flush);
    if (r == Z_STREAM_ERROR) throw std::runtime_error("gzip: deflate failed");
    file_.write(std::string_view(reinterpret_cast<const char*>(z_->out.data()), z_->out.size() - z_->s.avail_out));
  } while (z_->s.avail_out == 0);
}

void GzipWriter::write(std::string_view s) {
  z_->s.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(s.data()));
  z_->s.avail_in = static_cast<uInt>(s.size());
  deflate_into_file(Z_NO_FLUSH);
}

void GzipWriter::finish() {
  z_->s.avail_in = 0;
  deflate_into_file(Z_FINISH);
}

CsvWriter::CsvWriter(AtomicFile& file, const std::vector<std::string>& columns)
    : CsvWriter([&file](std::string_view s) { file.write(s); }, columns) {}

CsvWriter::CsvWriter(Out out, const std::vector<std::string>& columns) : out_(std::move(out)), n_(columns.size()) {
  std::string header;
  for (std::size_t i = 0; i < columns.size(); ++i) header += (i ? "," : "") + columns[i];
  out_(header + "\n");
}

void CsvWriter::row(std::span<const double> values) {
  if (values.size() != n_) throw std::logic_error("CsvWriter::row: wrong number of values");
  buf_.clear();
  char tmp[32];
  for (std::size_t i = 0; i < values.size(); ++i) {
    if (i) buf_.push_back(',');
    const auto r = std::to_chars(tmp, tmp + sizeof tmp, values[i]);
    buf_.append(tmp, r.ptr);
  }
  buf_.push_back('\n');
  out_(buf_);
}

namespace {
constexpr std::string_view kNpyMagic{"\x93NUMPY\x01\x00", 8};  // format version 1.0
constexpr std::size_t kNpyAlign = 64;         // the format's alignment of the data start
constexpr std::size_t kNpyRowDigits = 20;     // room for any uint64 row count
static_assert(std::endian::native == std::endian::little, "NpyWriter writes '<f8' from memory");
}  // namespace

NpyWriter::NpyWriter(AtomicFile& file, const std::vector<std::string>& columns) : file_(file), columns_(columns) {
  for (const std::string& c : columns_)
    if (c.find_first_of("'\\") != std::string::npos) throw std::logic_error("NpyWriter: a column name holds ' or \\: " + c);
  header_size_ = header(std::numeric_limits<std::uint64_t>::max()).size();  // the longest count: 20 digits
  static_assert(std::numeric_limits<std::uint64_t>::digits10 + 1 == kNpyRowDigits);
  file_.write(header(0));
}

std::string NpyWriter::header(std::uint64_t rows) const {
  std::string dict = "{'descr': [";
  for (const std::string& c : columns_) dict.append("('").append(c).append("', '<f8'), ");
  dict.append("], 'fortran_order': False, 'shape': (").append(std::to_string(rows)).append(",), }");
  // Padded with spaces to the size of the longest count's header (or the next 64 bytes), then '\n'.
  const std::size_t unpadded = kNpyMagic.size() + 2 + dict.size() + 1;
  std::size_t total = header_size_ ? header_size_ : (unpadded + kNpyAlign - 1) / kNpyAlign * kNpyAlign;
  if (total - kNpyMagic.size() - 2 > std::numeric_limits<std::uint16_t>::max())
    throw std::logic_error("NpyWriter: too many columns for a format 1.0 header");
  dict.append(total - unpadded, ' ').push_back('\n');
  const auto len = static_cast<std::uint16_t>(dict.size());
  std::string out(kNpyMagic);
  out.push_back(static_cast<char>(len & 0xff));
  out.push_back(static_cast<char>(len >> 8));
  return out + dict;
}

void NpyWriter::row(std::span<const double> values) {
  if (values.size() != columns_.size()) throw std::logic_error("NpyWriter::row: wrong number of values");
  file_.write(std::string_view(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(double)));
  ++rows_;
}

void NpyWriter::finish() { file_.write_at(0, header(rows_)); }

}  // namespace hydroarm::tools
