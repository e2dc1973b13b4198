#pragma once
// HTTP/1.1 framing between Beast and Service::handle, shared by the server (http_server.cpp)
// and the request fuzzer (fuzz/fuzz_http.cpp), so both parse with the same limits and answer
// framing errors the same way. Includes Beast: include it only in those translation units.
//
// Limits, all answered before the connection closes:
//   request target over 8 KiB -> 414; header fields over 8 KiB -> 431 (the parser buffers at most
//   their sum plus the start line); a body over Service's limit -> 413 (from Content-Length,
//   before reading it); a Transfer-Encoding other than chunked -> 501; any other framing error
//   (bad Content-Length, bad chunk, bad start line) -> 400.

#include <algorithm>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <cctype>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>

#include "server/service.hpp"

namespace hydroarm::server {

struct TransportLimits {
  std::size_t max_target_bytes = 8 * 1024;
  std::size_t max_field_bytes = 8 * 1024;  // all header fields together
  std::size_t max_body_bytes = 64 * 1024;  // ServiceConfig::max_body_bytes
  // What the parser buffers of a header before giving up; the target and the fields are then
  // checked against their own limits (check_header), so each gets its own status.
  std::size_t header_limit() const { return 4 * (max_target_bytes + max_field_bytes); }
};

namespace codec {

namespace beast = boost::beast;
namespace http = beast::http;
using Request = http::request<http::string_body>;
using Parser = http::request_parser<http::string_body>;

inline void configure(Parser& p, const TransportLimits& lim) {
  p.header_limit(static_cast<std::uint32_t>(lim.header_limit()));
  p.body_limit(lim.max_body_bytes);  // checked against Content-Length as soon as the header is read
}

// The answer to a parse error of parser `p`.
inline HttpResponse framing_error(const beast::error_code& ec, const Parser& p, const TransportLimits& lim) {
  if (ec == http::error::body_limit)
    return problem(413, "", "the body is over the limit of " + std::to_string(lim.max_body_bytes) + " bytes");
  if (ec == http::error::header_limit) {
    // Beast parses the start line as soon as it is whole: no target yet means it was the culprit.
    if (p.get().target().empty())
      return problem(414, "", "the request target is over " + std::to_string(lim.max_target_bytes) + " bytes");
    return problem(431, "", "the request header is over " + std::to_string(lim.header_limit()) + " bytes");
  }
  return problem(400, "", "malformed HTTP request: " + ec.message());
}

// Checks of a parsed header, before its body is read.
inline std::optional<HttpResponse> check_header(const Parser& p, const TransportLimits& lim) {
  const auto& h = p.get();
  if (h.target().size() > lim.max_target_bytes)
    return problem(414, "", "the request target is over " + std::to_string(lim.max_target_bytes) + " bytes");
  std::size_t fields = 0;
  for (const auto& f : h) fields += f.name_string().size() + f.value().size() + 4;  // ": " and CRLF
  if (fields > lim.max_field_bytes)
    return problem(431, "", "the header fields are over " + std::to_string(lim.max_field_bytes) + " bytes");
  // Beast reads a body only for chunked or Content-Length; any other coding (gzip, ...) would
  // be read as an empty body and its bytes as the next request (RFC 9112 6.1: 501 or 400).
  // RFC 9112 3.2: exactly one Host in HTTP/1.1 (two could smuggle a second name past the Host check).
  if (h.count(http::field::host) > 1 || (h.version() >= 11 && h.count(http::field::host) == 0))
    return problem(400, "", "an HTTP/1.1 request needs exactly one Host header", "host");
  // Only "chunked" alone: "gzip, chunked" would hand the service a compressed body.
  if (h.count(http::field::transfer_encoding) &&
      (!p.chunked() || h.count(http::field::transfer_encoding) > 1 ||
       !beast::iequals(h[http::field::transfer_encoding], "chunked")))
    return problem(501, "", "Transfer-Encoding \"" + std::string(h[http::field::transfer_encoding]) +
                                "\" is not supported (only chunked)");
  return std::nullopt;
}

// RFC 6455 4.1: the key is 16 random bytes in base64 (24 characters, "==" at the end). Beast
// accepts an empty one.
inline bool valid_websocket_key(std::string_view key) {
  if (key.size() != 24 || key.substr(22) != "==") return false;
  for (const char c : key.substr(0, 22))
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '+' && c != '/') return false;
  return true;
}

// Beast's request as the service's plain struct. Header names lower-case; a field sent twice is
// joined with ", " (RFC 9110 5.3), so e.g. two Authorization headers never pass as one token.
inline HttpRequest to_service_request(const Request& req) {
  HttpRequest in;
  in.method = std::string(req.method_string());
  in.target = std::string(req.target());
  in.body = req.body();
  for (const auto& f : req) {
    std::string name(f.name_string());
    std::transform(name.begin(), name.end(), name.begin(), [](unsigned char c) { return std::tolower(c); });
    auto [it, fresh] = in.headers.emplace(name, std::string(f.value()));
    if (!fresh) it->second += ", " + std::string(f.value());
  }
  return in;
}

// The service's answer as Beast's response; a HEAD answer keeps the GET's Content-Length and
// carries no body (RFC 9110 9.3.2). Always HTTP/1.1, whatever the request's minor version (RFC
// 9110 6.2: the server's own version); an HTTP/1.0 client still gets its close after the answer.
inline http::response<http::string_body> to_beast_response(const HttpResponse& r, bool head, unsigned /*version*/,
                                                           bool keep_alive) {
  http::response<http::string_body> res(static_cast<http::status>(r.status), 11);
  res.set(http::field::server, std::string("hydroarm/") + kVersion);
  res.set(http::field::content_type, r.content_type);
  res.set(http::field::cache_control, "no-store");
  for (const auto& [k, v] : r.headers) res.set(k, v);
  res.keep_alive(keep_alive);
  if (head) {
    res.content_length(r.body.size());
  } else {
    res.body() = r.body;
    res.prepare_payload();
  }
  return res;
}

}  // namespace codec

// Parses raw bytes as one or more pipelined requests, answers each through `service` as the
// server would, and returns the responses as written. Stops after a framing error's answer (the
// server then closes) or at a request that is not complete. For the fuzzer and tests.
inline std::string serve_bytes(Service& service, std::string_view bytes, const TransportLimits& lim = {}) {
  namespace http = codec::http;
  std::string out;
  auto write = [&](const HttpResponse& r, bool head, unsigned version, bool keep_alive) {
    auto res = codec::to_beast_response(r, head, version, keep_alive);
    std::ostringstream os;
    os << res.base();
    out += os.str();
    if (!head) out += res.body();
  };
  while (!bytes.empty()) {
    codec::Parser p;
    codec::configure(p, lim);
    p.eager(true);
    codec::beast::error_code ec;
    std::size_t used = 0;
    bool header_checked = false;
    while (!p.is_done()) {
      const std::size_t n = p.put(boost::asio::buffer(bytes.data() + used, bytes.size() - used), ec);
      used += n;
      // Every byte left was offered: what is missing never comes (the server would time out).
      if (ec == http::error::need_more) return out;
      if (ec) {
        write(codec::framing_error(ec, p, lim), false, 11, false);
        return out;
      }
      if (p.is_header_done() && !header_checked) {
        header_checked = true;
        if (auto err = codec::check_header(p, lim)) {
          write(*err, false, 11, false);
          return out;
        }
      }
      if (n == 0 && !p.is_done()) return out;  // no progress: wait for bytes that never come
    }
    if (!header_checked)  // a message without a body is done with its header
      if (auto err = codec::check_header(p, lim)) {
        write(*err, false, 11, false);
        return out;
      }
    bytes.remove_prefix(used);
    const auto& req = p.get();
    const HttpRequest in = codec::to_service_request(req);
    HttpResponse r = service.handle(in);
    // The server sends a stream in parts; here it is joined, up to a bound (a fuzzer's memory).
    constexpr std::size_t kMaxJoinedBytes = 16 << 20;
    if (r.stream && req.method() != http::verb::head)
      while (r.body.size() < kMaxJoinedBytes && r.stream(r.body)) {
      }
    write(r, req.method() == http::verb::head, req.version(), req.keep_alive());
    if (!req.keep_alive()) break;
  }
  return out;
}

}  // namespace hydroarm::server
