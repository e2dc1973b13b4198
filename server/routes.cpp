#include "server/routes.hpp"

#include <algorithm>
#include <charconv>
#include <cstring>
#include <stdexcept>

namespace hydroarm::server {

namespace {

constexpr std::pair<Method, const char*> kMethods[] = {{kGet, "GET"}, {kPost, "POST"}, {kPatch, "PATCH"}, {kDelete, "DELETE"}};

// "/a/b/" -> {"a", "b", ""}: the segments after the leading '/'.
std::vector<std::string_view> segments(std::string_view path) {
  std::vector<std::string_view> out;
  if (!path.empty() && path.front() == '/') path.remove_prefix(1);
  for (;;) {
    const auto slash = path.find('/');
    out.push_back(path.substr(0, slash));
    if (slash == std::string_view::npos) return out;
    path.remove_prefix(slash + 1);
  }
}

}  // namespace

std::vector<std::string> method_names(Methods m) {
  std::vector<std::string> out;
  for (const auto& [bit, name] : kMethods)
    if (m & bit) out.emplace_back(name);
  return out;
}

std::string allow_header(Methods m) {
  std::string out;
  for (const auto& name : method_names(m)) {
    out += (out.empty() ? "" : ", ") + name;
    if (name == "GET") out += ", HEAD";
  }
  return out;
}

Methods method_bit(const std::string& method) {
  if (method == "HEAD") return kGet;  // HEAD: GET without the body
  for (const auto& [bit, name] : kMethods)
    if (method == name) return bit;
  return 0;
}

bool split_target(const std::string& raw, std::string& path, Query& query) {
  std::string target = raw;
  // Absolute form (RFC 9112 3.2.2): "http://host/path?q" names the path after the authority.
  for (const char* scheme : {"http://", "https://"})
    if (lower(target.substr(0, std::strlen(scheme))) == scheme) {
      const auto slash = target.find_first_of("/?", std::strlen(scheme));
      target = slash == std::string::npos ? "/" : target.substr(slash);
    }
  if (target.empty() || target[0] != '/') return false;
  const auto qpos = target.find('?');
  path = url_decode(target.substr(0, qpos));
  query = parse_query(qpos == std::string::npos ? "" : target.substr(qpos + 1));
  return true;
}

bool is_hex_id(std::string_view s, std::size_t digits) {
  return s.size() == digits &&
         std::all_of(s.begin(), s.end(), [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

const std::string& RouteParams::text(std::string_view name) const {
  for (const auto& [n, v] : texts)
    if (n == name) return v;
  throw std::out_of_range("no path segment {" + std::string(name) + "}");
}

std::int64_t RouteParams::operator[](std::string_view name) const {
  for (const auto& [n, v] : values)
    if (n == name) return v;
  throw std::out_of_range("no path segment {" + std::string(name) + "}");
}

HttpResponse method_not_allowed(const std::string& method, const std::string& path, Methods allowed) {
  const std::string allow = allow_header(allowed);
  HttpResponse r = problem(405, "", method + " is not allowed on " + path + "; allowed: " + allow);
  r.headers.emplace_back("Allow", allow);
  return r;
}

RouteTable::RouteTable(std::string prefix, std::vector<SegmentType> types, std::vector<Route> routes, Route outside)
    : prefix_(std::move(prefix)), types_(std::move(types)), routes_(std::move(routes)), outside_(std::move(outside)) {
  for (const Route& r : routes_) {
    if (r.pattern.empty() || r.pattern.front() != '/') throw std::logic_error("route pattern " + r.pattern + " is no path");
    std::vector<Segment> p;
    for (const std::string_view s : segments(r.pattern)) {
      Segment seg{std::string(s), -1};
      if (s.size() >= 2 && s.front() == '{' && s.back() == '}') {
        seg.text = std::string(s.substr(1, s.size() - 2));
        for (std::size_t t = 0; t < types_.size(); ++t)
          if (types_[t].name == seg.text) seg.type = static_cast<int>(t);
        if (seg.type < 0) throw std::logic_error("route " + r.pattern + ": no segment type {" + seg.text + "}");
      }
      p.push_back(std::move(seg));
    }
    patterns_.push_back(std::move(p));
  }
}

RouteTable::Fit RouteTable::fit(std::size_t route, const std::vector<std::string_view>& path, RouteParams& params,
                                std::string& bad) const {
  const std::vector<Segment>& pattern = patterns_[route];
  params.values.clear();
  params.texts.clear();
  for (std::size_t i = 0; i < pattern.size(); ++i) {
    if (i >= path.size()) return Fit::No;
    const Segment& seg = pattern[i];
    if (seg.type < 0) {
      if (path[i] != seg.text) return Fit::No;
      continue;
    }
    const SegmentType& type = types_[static_cast<std::size_t>(seg.type)];
    if (type.hex_digits > 0) {
      if (!is_hex_id(path[i], type.hex_digits)) {
        bad = "no " + type.noun + " \"" + std::string(path[i]) + "\" (" + type.noun + " ids are " +
              std::to_string(type.hex_digits) + " lowercase hex digits)";
        return Fit::BadValue;
      }
      params.texts.emplace_back(seg.text, std::string(path[i]));
      continue;
    }
    std::int64_t v = 0;
    const auto r = std::from_chars(path[i].data(), path[i].data() + path[i].size(), v);
    if (r.ec != std::errc() || r.ptr != path[i].data() + path[i].size() || v <= 0) {
      const std::string& noun = type.noun;
      bad = "no " + noun + " \"" + std::string(path[i]) + "\" (" + noun + " ids are positive integers)";
      return Fit::BadValue;
    }
    params.values.emplace_back(seg.text, v);
  }
  if (path.size() == pattern.size()) return Fit::Yes;
  // One trailing '/' after a typed segment that ends the pattern.
  const bool trailing_slash = path.size() == pattern.size() + 1 && path.back().empty() && pattern.back().type >= 0;
  return trailing_slash ? Fit::Yes : Fit::No;
}

bool RouteTable::under_prefix(const std::string& path) const {
  return path.rfind(prefix_ + "/", 0) == 0 || path == prefix_;
}

const Route* RouteTable::find(const std::string& path) const {
  const std::vector<std::string_view> segs = segments(path);
  RouteParams params;
  std::string bad;
  for (std::size_t i = 0; i < routes_.size(); ++i)
    if (fit(i, segs, params, bad) == Fit::Yes) return &routes_[i];
  return under_prefix(path) ? nullptr : &outside_;
}

RouteMatch RouteTable::match(const std::string& method, const std::string& path) const {
  RouteMatch m;
  const Methods bit = method_bit(method);
  const std::vector<std::string_view> segs = segments(path);
  Methods allowed = 0;
  std::string bad;
  RouteParams params;
  for (std::size_t i = 0; i < routes_.size(); ++i) {
    std::string bad_here;
    const Fit f = fit(i, segs, params, bad_here);
    if (f == Fit::BadValue && bad.empty()) bad = std::move(bad_here);
    if (f != Fit::Yes) continue;
    allowed |= routes_[i].methods;
    if ((bit & routes_[i].methods) && !m.route) {
      m.route = &routes_[i];
      m.params = params;
    }
  }
  if (m.route) return m;
  if (!allowed && !under_prefix(path)) {  // no route outside the prefix fits: a static file
    if (bit & outside_.methods)
      m.route = &outside_;
    else
      m.answer = method_not_allowed(method, path, outside_.methods);
    return m;
  }
  if (allowed)
    m.answer = method_not_allowed(method, path, allowed);
  else
    m.answer = problem(404, "", bad.empty() ? "no endpoint " + path : bad);
  return m;
}

}  // namespace hydroarm::server
