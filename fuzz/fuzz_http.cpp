// Fuzz target: raw HTTP bytes -> server::serve_bytes (server/http_codec.hpp: the server's own
// Beast parser and limits, one or more pipelined requests) -> Service::handle -> the responses
// as written.
//
// One Service for the whole process, built in LLVMFuzzerInitialize as the server builds it: its
// store in a fresh temporary directory, the repository's web root and experiment, real time.
// It runs its real threads (a rig run after a POST /api/runs, batch workers after POST
// /api/experiments, the store writer), so an input may find the Service in a state earlier
// inputs left it in. It is destroyed at exit (joins its threads, flushes the store), then the
// directory is removed.
//
// Findings: a sanitizer report, an exception out of serve_bytes, a response not starting with
// "HTTP/1.1 " or with status 500 (Service::handle turns unexpected exceptions into 500).

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>

#include <spdlog/spdlog.h>

#include "fuzz/fuzz_check.hpp"
#include "server/http_codec.hpp"
#include "server/service.hpp"

using namespace hydroarm;
namespace fs = std::filesystem;

namespace {

struct Fixture {
  fs::path dir;
  std::unique_ptr<server::Service> service;
  ~Fixture() {
    service.reset();  // stops the rig and the batch workers, drains the store
    std::error_code ec;
    fs::remove_all(dir, ec);
  }
};

Fixture& fixture() {
  static Fixture f;
  return f;
}

// Content-Length of a serialized response header (0 if none: 204, ...).
std::size_t content_length(std::string_view header) {
  std::size_t pos = 0;
  while ((pos = header.find("\r\n", pos)) != std::string_view::npos) {
    pos += 2;
    const std::string_view line = header.substr(pos, header.find("\r\n", pos) - pos);
    constexpr std::string_view name = "content-length:";
    if (line.size() > name.size()) {
      bool match = true;
      for (std::size_t i = 0; i < name.size() && match; ++i)
        match = std::tolower(static_cast<unsigned char>(line[i])) == name[i];
      if (match) return std::strtoull(std::string(line.substr(name.size())).c_str(), nullptr, 10);
    }
  }
  return 0;
}

// Splits the serialized responses and checks each. A HEAD answer has a Content-Length but no
// body: a response followed right after its header by the next status line, or by nothing,
// is taken as one (no body of ours starts with "HTTP/1.1 ").
void check_responses(std::string_view out, std::string_view input) {
  std::size_t k = 0;
  while (!out.empty()) {
    const std::string where = "response " + std::to_string(k) + " to the input " +
                              std::to_string(input.size()) + " bytes";
    FUZZ_CHECK(out.substr(0, 9) == "HTTP/1.1 ", where + " starts with \"" + std::string(out.substr(0, 40)) + "\"");
    const auto end = out.find("\r\n\r\n");
    FUZZ_CHECK(end != std::string_view::npos, where + ": no end of header");
    const std::string_view header = out.substr(0, end + 4);
    FUZZ_CHECK(out.substr(9, 4) != "500 ", where + ": status 500 (an unexpected exception in the service):\n" +
                                               std::string(out.substr(0, std::min<std::size_t>(out.size(), 2000))));
    out.remove_prefix(header.size());
    std::size_t body = content_length(header);
    if (out.empty() || out.substr(0, 9) == "HTTP/1.1 ") body = 0;  // HEAD (last, or followed by the next)
    FUZZ_CHECK(body <= out.size(), where + ": Content-Length " + std::to_string(body) + " but " +
                                       std::to_string(out.size()) + " bytes follow");
    out.remove_prefix(body);
    ++k;
  }
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  spdlog::set_level(spdlog::level::warn);  // also builds spdlog's registry before the fixture (destroyed after it)
  Fixture& f = fixture();
  const char* tmp = std::getenv("TMPDIR");
  std::string tmpl = std::string(tmp && *tmp ? tmp : "/tmp") + "/hydroarm-fuzz-http-XXXXXX";
  if (!mkdtemp(tmpl.data())) hydroarm::fuzz::fail("mkdtemp " + tmpl + " failed");
  f.dir = tmpl;
  server::ServiceConfig cfg;
  cfg.db_path = (f.dir / "hydroarm.db").string();
  cfg.web_root = HYDROARM_SOURCE_DIR "/web";
  cfg.experiment_path = HYDROARM_SOURCE_DIR "/experiments/swing_diarc_ls.json";
  cfg.target_realtime_factor = 1.0;
  f.service = std::make_unique<server::Service>(cfg);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  std::string out;
  try {
    out = server::serve_bytes(*fixture().service, bytes);
  } catch (const std::exception& ex) {
    fuzz::unexpected("serve_bytes", ex);
  }
  check_responses(out, bytes);
  return 0;
}
