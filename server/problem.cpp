#include "server/problem.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <sstream>

#include "model/json_fields.hpp"

namespace hydroarm::server {

using nlohmann::json;

namespace {

const char* reason(int status) {
  switch (status) {
    case 400: return "Bad Request";
    case 401: return "Unauthorized";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 403: return "Forbidden";
    case 409: return "Conflict";
    case 413: return "Content Too Large";
    case 414: return "URI Too Long";
    case 415: return "Unsupported Media Type";
    case 422: return "Unprocessable Content";
    case 429: return "Too Many Requests";
    case 431: return "Request Header Fields Too Large";
    case 500: return "Internal Server Error";
    case 501: return "Not Implemented";
    case 503: return "Service Unavailable";
    default: return "Error";
  }
}

}  // namespace

HttpResponse problem(int status, const std::string& title, const std::string& detail, const std::string& field,
                     const json& extra) {
  json j = {{"type", "about:blank"}, {"title", title.empty() ? reason(status) : title}, {"status", status}, {"detail", detail}};
  if (!field.empty()) j["field"] = field;
  if (extra.is_object()) j.update(extra);
  HttpResponse r = json_response(status, j);
  r.content_type = "application/problem+json";
  return r;
}

std::string dump_safe(const json& j) { return j.dump(-1, ' ', false, json::error_handler_t::replace); }

HttpResponse json_response(int status, const json& j) {
  HttpResponse r;
  r.status = status;
  r.body = dump_safe(j);
  return r;
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return std::tolower(c); });
  return s;
}

std::string field_of(const std::string& msg) {
  const auto a = msg.find("field '");
  if (a == std::string::npos) return "";
  const auto b = msg.find('\'', a + 7);
  return b == std::string::npos ? "" : msg.substr(a + 7, b - a - 7);
}

std::string url_decode(const std::string& s) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size()) {
      int v = 0;
      const auto r = std::from_chars(s.data() + i + 1, s.data() + i + 3, v, 16);
      if (r.ec == std::errc() && r.ptr == s.data() + i + 3) {
        out.push_back(static_cast<char>(v));
        i += 2;
        continue;
      }
    }
    out.push_back(s[i] == '+' ? ' ' : s[i]);
  }
  return out;
}

Query parse_query(const std::string& q) {
  Query m;
  std::stringstream ss(q);
  std::string kv;
  while (std::getline(ss, kv, '&')) {
    if (kv.empty()) continue;
    const auto eq = kv.find('=');
    m[url_decode(kv.substr(0, eq))] = eq == std::string::npos ? "" : url_decode(kv.substr(eq + 1));
  }
  return m;
}

bool parse_body(const std::string& body, json& out, HttpResponse& err, bool allow_empty) {
  if (body.empty() && allow_empty) {
    out = json::object();
    return true;
  }
  try {
    out = parse_json_text(body, "request body");
  } catch (const FieldError& e) {  // syntax, nesting deeper than kMaxJsonDepth
    err = problem(400, "Malformed JSON", e.what());
    return false;
  }
  if (!out.is_object()) {
    err = problem(422, "Wrong type", "the request body must be a JSON object", "(body)");
    return false;
  }
  return true;
}

bool query_int(const Query& q, const char* key, int lo, int hi, int& out, HttpResponse& err) {
  auto it = q.find(key);
  if (it == q.end()) return true;
  int v = 0;
  const auto r = std::from_chars(it->second.data(), it->second.data() + it->second.size(), v);
  if (r.ec != std::errc() || r.ptr != it->second.data() + it->second.size() || v < lo || v > hi) {
    err = problem(422, "Out of range",
                  std::string("query ") + key + " = \"" + it->second + "\" must be an integer in [" +
                      std::to_string(lo) + ", " + std::to_string(hi) + "]",
                  key);
    return false;
  }
  out = v;
  return true;
}

}  // namespace hydroarm::server
