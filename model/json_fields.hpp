#pragma once
// Strict JSON <-> struct mapping with one key list per struct.
//
// A struct declares its fields once, in a `visit_fields(V& v, S& s)` overload, naming each
// key (unit-suffixed), its allowed range and unit. The same list then serves:
//   JsonIn  - reads and validates (missing / wrong type / non-finite / out of range /
//             unknown key all fail with the file, the field path, the value and the range);
//   JsonOut - writes the struct back as JSON with the same keys;
//   JsonSchema - describes each field (path, type, range, unit) for clients.
// Used for the plant parameter file and (later) experiment files.

#include <array>
#include <cmath>
#include <cstdint>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace hydroarm {

// Thrown for any bad field: what() is the full, user-facing message.
class FieldError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Range {
  double lo;
  double hi;
};

// Per-entry ranges of a vector whose bounds are other fields (0 <= coulomb0_n[i] <= coulomb_max_n[i]).
using Ranges = std::vector<Range>;
// [lo_factor * hi[i], hi[i]] for each entry: lo_factor 0 for [0, hi], -1 for [-hi, hi].
template <class Vec>
Ranges ranges_up_to(const Vec& hi, double lo_factor) {
  Ranges r;
  for (long i = 0; i < static_cast<long>(hi.size()); ++i) r.push_back({lo_factor * hi[i], hi[i]});
  return r;
}

// Formats "source: field 'path' ..." messages; shared by readers and cross-field checks.
[[noreturn]] void field_error(const std::string& source, const std::string& path,
                              const std::string& what);
std::string describe_range(Range r, const char* unit);
std::string describe_ranges(const Ranges& r, const char* unit);  // one range if all are the same
// A number as messages show it (up to 12 significant digits).
std::string format_number(double v);

class JsonIn {
 public:
  JsonIn(const nlohmann::json& j, std::string path, std::string source);
  // For a wrapper around a single value: `path` names the value itself.
  JsonIn(nlohmann::json j, std::string path, std::string source, bool single);

  void number(const char* key, double& out, Range r, const char* unit);
  void integer(const char* key, int& out, int lo, int hi);
  void seed(const char* key, std::uint64_t& out);
  void flag(const char* key, bool& out);
  void text(const char* key, std::string& out, const std::vector<std::string>& allowed);

  template <class S>
  void object(const char* key, S& out) {
    JsonIn sub(child(key, "an object"), sub_path(key), source_);
    visit_fields(sub, out);
    sub.finish();
  }

  template <class S, std::size_t N>
  void array(const char* key, std::array<S, N>& out) {
    const nlohmann::json& a = child(key, "an array");
    if (!a.is_array() || a.size() != N)
      field_error(source_, sub_path(key),
                  "= " + a.dump() + " must be an array of " + std::to_string(N) + " objects");
    for (std::size_t i = 0; i < N; ++i) element(a, key, i, out[i]);
  }

  // A fixed-size numeric array (e.g. a per-joint gain) of out.size() entries, each in r.
  template <class Vec>
  void vector(const char* key, Vec& out, Range r, const char* unit) {
    vector(key, out, Ranges(static_cast<std::size_t>(out.size()), r), unit);
  }
  // The same with a range per entry (r.size() == out.size()).
  template <class Vec>
  void vector(const char* key, Vec& out, const Ranges& r, const char* unit) {
    const nlohmann::json& a = child(key, "an array of numbers");
    if (!a.is_array() || static_cast<long>(a.size()) != static_cast<long>(out.size()))
      field_error(source_, sub_path(key), "= " + a.dump() + " must be an array of " + std::to_string(out.size()) +
                                              " numbers in " + describe_ranges(r, unit));
    for (long i = 0; i < static_cast<long>(out.size()); ++i) {
      JsonIn wrap(nlohmann::json::object({{"v", a[static_cast<std::size_t>(i)]}}), sub_path(key) + "[" + std::to_string(i) + "]", source_, true);
      wrap.number("v", out[i], r[static_cast<std::size_t>(i)], unit);
    }
  }

  // A list of objects of any length.
  template <class S>
  void list(const char* key, std::vector<S>& out) {
    const nlohmann::json& a = child(key, "an array");
    if (!a.is_array()) field_error(source_, sub_path(key), "= " + a.dump() + " must be an array of objects");
    out.assign(a.size(), S{});
    for (std::size_t i = 0; i < a.size(); ++i) element(a, key, i, out[i]);
  }

  // A JSON value taken as it is (e.g. a merge patch validated elsewhere).
  void raw(const char* key, nlohmann::json& out) { out = child(key, "a JSON value"); }

  // Optional fields: absent keys keep the value already in `out` (the default).
  bool has(const char* key) const { return j_.contains(key); }
  template <class F>
  void optional(const char* key, F&& read) {
    seen_.insert(key);
    if (j_.contains(key)) read(*this);
  }

  // Fails on keys the struct does not declare (typos must not pass silently).
  void finish() const;

  const std::string& path() const { return path_; }
  const std::string& source() const { return source_; }

 private:
  const nlohmann::json& child(const char* key, const char* expected);
  std::string sub_path(const char* key) const;
  // Element i of the array a (at key) read strictly into `out`, its path naming the index.
  template <class S>
  void element(const nlohmann::json& a, const char* key, std::size_t i, S& out) {
    JsonIn sub(a[i], sub_path(key) + "[" + std::to_string(i) + "]", source_);
    visit_fields(sub, out);
    sub.finish();
  }
  friend class JsonOut;

  nlohmann::json owned_;  // only for single-value wrappers
  const nlohmann::json& j_;
  bool single_ = false;
  std::string path_;
  std::string source_;
  std::set<std::string> seen_;
};

class JsonOut {
 public:
  explicit JsonOut(nlohmann::ordered_json& j) : j_(j) {}

  void number(const char* key, const double& v, Range, const char*) {
    if (!std::isnan(v)) j_[key] = v;  // NaN marks "not set" (optional fields)
  }
  void raw(const char* key, const nlohmann::json& v) { j_[key] = nlohmann::ordered_json::parse(v.dump()); }
  void integer(const char* key, const int& v, int, int) { j_[key] = v; }
  void seed(const char* key, const std::uint64_t& v) { j_[key] = v; }
  void flag(const char* key, const bool& v) { j_[key] = v; }
  void text(const char* key, const std::string& v, const std::vector<std::string>&) { j_[key] = v; }

  template <class S>
  void object(const char* key, const S& s) {
    nlohmann::ordered_json sub = nlohmann::ordered_json::object();
    JsonOut out(sub);
    visit_fields(out, const_cast<S&>(s));  // JsonOut only reads
    j_[key] = std::move(sub);
  }

  template <class Vec>
  void vector(const char* key, const Vec& v, Range, const char*) {
    vector(key, v, Ranges{}, "");
  }
  template <class Vec>
  void vector(const char* key, const Vec& v, const Ranges&, const char*) {
    nlohmann::ordered_json arr = nlohmann::ordered_json::array();
    for (long i = 0; i < static_cast<long>(v.size()); ++i) arr.push_back(static_cast<double>(v[i]));
    j_[key] = std::move(arr);
  }

  template <class S>
  void list(const char* key, const std::vector<S>& items) {
    objects(key, items);
  }

  bool has(const char*) const { return true; }
  template <class F>
  void optional(const char*, F&& write) {
    write(*this);
  }

  template <class S, std::size_t N>
  void array(const char* key, const std::array<S, N>& a) {
    objects(key, a);
  }

 private:
  // A sequence of structs (std::array or std::vector) as an array of objects.
  template <class Seq>
  void objects(const char* key, const Seq& items) {
    nlohmann::ordered_json arr = nlohmann::ordered_json::array();
    using S = typename Seq::value_type;
    for (const S& s : items) {
      nlohmann::ordered_json sub = nlohmann::ordered_json::object();
      JsonOut out(sub);
      visit_fields(out, const_cast<S&>(s));
      arr.push_back(std::move(sub));
    }
    j_[key] = std::move(arr);
  }
  nlohmann::ordered_json& j_;
};

// The third reader of the one key list: each field's declaration as a flat map from its path
// ("gains.k1_1_s", "trajectory.joints[0].amplitude_rad") to {type, min, max, unit, values}, so a
// client's input limits are the parser's. Ranges that depend on other fields (payload0_kg within
// [payload_min_kg, payload_max_kg]) come as the visited struct's values make them. Types:
// number, integer, boolean, enum (values), string, vector (size; min and max per entry), object
// (a free-form merge patch), list (objects of any count).
class JsonSchema {
 public:
  JsonSchema(nlohmann::ordered_json& out, std::string prefix) : out_(out), prefix_(std::move(prefix)) {}

  void number(const char* key, const double&, Range r, const char* unit) {
    put(key, {{"type", "number"}, {"min", r.lo}, {"max", r.hi}, {"unit", unit}});
  }
  void integer(const char* key, const int&, int lo, int hi) { put(key, {{"type", "integer"}, {"min", lo}, {"max", hi}, {"unit", ""}}); }
  void seed(const char* key, const std::uint64_t&) {
    put(key, {{"type", "integer"}, {"min", 0}, {"max", UINT64_MAX}, {"unit", ""}});
  }
  void flag(const char* key, const bool&) { put(key, {{"type", "boolean"}}); }
  void text(const char* key, const std::string&, const std::vector<std::string>& allowed) {
    if (allowed.empty()) put(key, {{"type", "string"}});
    else put(key, {{"type", "enum"}, {"values", allowed}});
  }
  void raw(const char* key, const nlohmann::json&) { put(key, {{"type", "object"}}); }
  template <class S>
  void list(const char* key, const std::vector<S>&) {
    put(key, {{"type", "list"}});
  }
  template <class Vec>
  void vector(const char* key, const Vec& v, Range r, const char* unit) {
    vector(key, v, Ranges(static_cast<std::size_t>(v.size()), r), unit);
  }
  template <class Vec>
  void vector(const char* key, const Vec& v, const Ranges& r, const char* unit) {
    nlohmann::ordered_json lo = nlohmann::ordered_json::array(), hi = nlohmann::ordered_json::array();
    for (const Range& x : r) {
      lo.push_back(x.lo);
      hi.push_back(x.hi);
    }
    put(key, {{"type", "vector"}, {"size", v.size()}, {"min", lo}, {"max", hi}, {"unit", unit}});
  }
  template <class S>
  void object(const char* key, S& s) {
    JsonSchema sub(out_, path(key));
    visit_fields(sub, s);
  }
  template <class S, std::size_t N>
  void array(const char* key, std::array<S, N>& a) {  // per index: the paths the parser's errors name
    for (std::size_t i = 0; i < N; ++i) {
      JsonSchema sub(out_, path(key) + "[" + std::to_string(i) + "]");
      visit_fields(sub, a[i]);
    }
  }
  bool has(const char*) const { return true; }
  template <class F>
  void optional(const char*, F&& describe) {
    describe(*this);
  }

 private:
  std::string path(const char* key) const { return prefix_.empty() ? std::string(key) : prefix_ + "." + key; }
  void put(const char* key, nlohmann::ordered_json entry) { out_[path(key)] = std::move(entry); }
  nlohmann::ordered_json& out_;
  std::string prefix_;
};

// Reads a whole struct from a JSON document (top-level object), strictly.
template <class S>
S read_struct(const nlohmann::json& j, const std::string& source) {
  if (!j.is_object()) field_error(source, "(top level)", "must be a JSON object");
  S s{};
  JsonIn in(j, "", source);
  visit_fields(in, s);
  in.finish();
  return s;
}

// Keys come out in declaration order.
template <class S>
nlohmann::ordered_json write_struct(const S& s) {
  nlohmann::ordered_json j = nlohmann::ordered_json::object();
  JsonOut out(j);
  visit_fields(out, const_cast<S&>(s));
  return j;
}

// Deepest nesting of arrays/objects accepted from outside (files, requests). Our documents nest
// at most 4 deep; the bound keeps the recursive code that walks a document (merge_overrides,
// dump) off the end of the stack whatever the input.
inline constexpr int kMaxJsonDepth = 64;
// Parses JSON text, turning syntax errors and nesting beyond kMaxJsonDepth into FieldError
// naming the source.
nlohmann::json parse_json_text(const std::string& text, const std::string& source);
nlohmann::json read_json_file(const std::string& path);

}  // namespace hydroarm
