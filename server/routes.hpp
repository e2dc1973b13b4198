#pragma once
// The route table: each route a method set, a path pattern with typed segments and a handler;
// the matcher answers 404 for an unknown path and 405 (with Allow) for a known path asked with
// another method. Service::routes() is the service's table (service.cpp); its patterns are the
// OpenAPI document's paths (tests/test_routes.cpp keeps the two equal).
//
// A pattern is '/'-separated: literal segments and typed ones, "{name}", written as OpenAPI
// writes them ("/api/runs/{id}/samples"). A typed segment is a positive integer (std::from_chars,
// the whole segment, > 0); one that is not is a 404 naming it ("no run \"x\" (run ids are
// positive integers)") once the literal segments before it matched. After a typed segment that
// ends the pattern, one trailing '/' is the same as none ("/api/runs/5/" is "/api/runs/5").
// HEAD is GET (the transport drops the body); Allow lists HEAD after GET.

#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "server/http_types.hpp"
#include "server/problem.hpp"

namespace hydroarm::server {

class Service;

enum Method : unsigned { kGet = 1u, kPost = 2u, kPatch = 4u, kDelete = 8u };
using Methods = unsigned;  // a set of Method bits

// GET, POST, PATCH, DELETE (in that order) of a set; HEAD is not named.
std::vector<std::string> method_names(Methods m);
// The Allow header of a set: "GET, HEAD, PATCH".
std::string allow_header(Methods m);
// A request's method as a bit: HEAD as GET; 0 for any other method (never allowed).
Methods method_bit(const std::string& method);

// Whether `s` is exactly `digits` lowercase hex digits (a sweep id).
bool is_hex_id(std::string_view s, std::size_t digits);

// "path?query" (or the absolute form "http://host/path?query") as the decoded path and the
// query; false if the target is no path.
bool split_target(const std::string& target, std::string& path, Query& query);

// A typed segment: its name in patterns and what its values number ("run": a 404 says
// `no run "x" (run ids are positive integers)`). A hex segment is exactly `hex_digits` lowercase
// hex digits (a sweep id), kept as text: `no sweep "x" (sweep ids are 16 hex digits)`.
struct SegmentType {
  std::string name;
  std::string noun;
  std::size_t hex_digits = 0;  // 0: a positive integer
};

// The typed segments' values of a matched path.
struct RouteParams {
  std::vector<std::pair<std::string, std::int64_t>> values;
  std::vector<std::pair<std::string, std::string>> texts;  // hex segments
  std::int64_t operator[](std::string_view name) const;  // std::out_of_range if not in the pattern
  const std::string& text(std::string_view name) const;  // a hex segment's value (std::out_of_range likewise)
};

struct RouteArgs {
  const HttpRequest& req;
  const std::string& path;  // decoded
  const Query& query;
  const RouteParams& params;
};

using Handler = HttpResponse (*)(Service&, const RouteArgs&);

struct Route {
  Methods methods;
  std::string pattern;
  Handler handler;
};

struct RouteMatch {
  const Route* route = nullptr;  // null: `answer` is the 404 or 405
  RouteParams params;
  HttpResponse answer;
};

class RouteTable {
 public:
  // Paths under `prefix` ("/api": the prefix itself and "/api/...") are matched against
  // `routes`; every other path goes to `outside` (its pattern is only a name; its methods apply)
  // unless a route outside the prefix fits it ("/metrics").
  // Throws std::logic_error for a pattern naming an unknown segment type.
  RouteTable(std::string prefix, std::vector<SegmentType> types, std::vector<Route> routes, Route outside);

  RouteMatch match(const std::string& method, const std::string& path) const;
  // The route whose pattern `path` fits whatever the method, `outside()` for a path outside the
  // prefix no route fits, null for one under it (monitoring labels: the pattern, never the path).
  const Route* find(const std::string& path) const;
  const std::vector<Route>& routes() const { return routes_; }
  const Route& outside() const { return outside_; }

 private:
  struct Segment {
    std::string text;  // literal text, or the typed segment's name
    int type = -1;     // index into types_; -1: literal
  };
  enum class Fit { No, Yes, BadValue };
  Fit fit(std::size_t route, const std::vector<std::string_view>& path, RouteParams& params, std::string& bad) const;
  bool under_prefix(const std::string& path) const;

  std::string prefix_;
  std::vector<SegmentType> types_;
  std::vector<Route> routes_;
  std::vector<std::vector<Segment>> patterns_;  // routes_[i]'s segments
  Route outside_;
};

// 405: `method` is not allowed on `path`; Allow lists `allowed`.
HttpResponse method_not_allowed(const std::string& method, const std::string& path, Methods allowed);

}  // namespace hydroarm::server
