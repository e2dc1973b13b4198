#include "model/json_fields.hpp"

#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>

namespace hydroarm {

std::string format_number(double v) {
  std::ostringstream os;
  os.precision(12);
  os << v;
  return os.str();
}

void field_error(const std::string& source, const std::string& path, const std::string& what) {
  throw FieldError(source + ": field '" + path + "' " + what);
}

std::string describe_range(Range r, const char* unit) {
  std::ostringstream os;  // (not operator+: GCC 12 -Wrestrict false positive, PR105329)
  os.precision(12);
  os << '[' << r.lo << ", " << r.hi << ']';
  if (unit && *unit) os << ' ' << unit;
  return os.str();
}

std::string describe_ranges(const Ranges& r, const char* unit) {
  bool same = true;
  for (const Range& x : r) same = same && x.lo == r.front().lo && x.hi == r.front().hi;
  if (same && !r.empty()) return describe_range(r.front(), unit);
  std::string out;
  for (const Range& x : r) out += (out.empty() ? "" : ", ") + describe_range(x, "");
  return out + (unit && *unit ? std::string(" ") + unit : std::string());
}

JsonIn::JsonIn(nlohmann::json j, std::string path, std::string source, bool single)
    : owned_(std::move(j)), j_(owned_), single_(single), path_(std::move(path)), source_(std::move(source)) {}

JsonIn::JsonIn(const nlohmann::json& j, std::string path, std::string source)
    : j_(j), path_(std::move(path)), source_(std::move(source)) {
  if (!j_.is_object())
    field_error(source_, path_.empty() ? "(top level)" : path_, "= " + j_.dump() + " must be an object");
}

std::string JsonIn::sub_path(const char* key) const {
  if (single_) return path_;
  return path_.empty() ? std::string(key) : path_ + "." + key;
}

const nlohmann::json& JsonIn::child(const char* key, const char* expected) {
  seen_.insert(key);
  auto it = j_.find(key);
  if (it == j_.end()) field_error(source_, sub_path(key), std::string("is missing; expected ") + expected);
  return *it;
}

void JsonIn::number(const char* key, double& out, Range r, const char* unit) {
  // The description only when it is needed: formatting it for every field was most of the cost
  // of reading an experiment (a sweep checks every member's).
  auto expected = [&] { return "a number in " + describe_range(r, unit); };
  const nlohmann::json& v = j_.contains(key) ? child(key, "") : child(key, expected().c_str());
  if (!v.is_number())
    field_error(source_, sub_path(key), "= " + v.dump() + " has the wrong type; expected " + expected());
  const double d = v.get<double>();
  if (!std::isfinite(d))
    field_error(source_, sub_path(key), "= " + format_number(d) + " is not finite; expected " + expected());
  if (d < r.lo || d > r.hi)
    field_error(source_, sub_path(key), "= " + format_number(d) + " is out of range; allowed " + describe_range(r, unit));
  out = d;
}

void JsonIn::integer(const char* key, int& out, int lo, int hi) {
  auto expected = [&] { return "an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]"; };
  const nlohmann::json& v = j_.contains(key) ? child(key, "") : child(key, expected().c_str());
  if (!v.is_number_integer())
    field_error(source_, sub_path(key), "= " + v.dump() + " has the wrong type; expected " + expected());
  const auto i = v.get<long long>();
  if (i < lo || i > hi)
    field_error(source_, sub_path(key), "= " + std::to_string(i) + " is out of range; allowed [" +
                                            std::to_string(lo) + ", " + std::to_string(hi) + "]");
  out = static_cast<int>(i);
}

void JsonIn::seed(const char* key, std::uint64_t& out) {
  const char* expected = "a non-negative integer";
  const nlohmann::json& v = child(key, expected);
  if (!v.is_number_unsigned() && !(v.is_number_integer() && v.get<long long>() >= 0))
    field_error(source_, sub_path(key), "= " + v.dump() + " has the wrong type; expected " + expected);
  out = v.get<std::uint64_t>();
}

void JsonIn::flag(const char* key, bool& out) {
  const nlohmann::json& v = child(key, "true or false");
  if (!v.is_boolean())
    field_error(source_, sub_path(key), "= " + v.dump() + " has the wrong type; expected true or false");
  out = v.get<bool>();
}

void JsonIn::text(const char* key, std::string& out, const std::vector<std::string>& allowed) {
  std::string list;
  for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + ("\"" + a + "\"");
  const std::string expected = "one of " + list;
  const nlohmann::json& v = child(key, expected.c_str());
  if (!v.is_string())
    field_error(source_, sub_path(key), "= " + v.dump() + " has the wrong type; expected " + expected);
  const auto s = v.get<std::string>();
  bool ok = allowed.empty();
  for (const auto& a : allowed) ok = ok || (a == s);
  if (!ok) field_error(source_, sub_path(key), "= \"" + s + "\" is not allowed; expected " + expected);
  out = s;
}

void JsonIn::finish() const {
  for (auto it = j_.begin(); it != j_.end(); ++it) {
    if (!seen_.count(it.key()))
      field_error(source_, sub_path(it.key().c_str()), "is not a known field (misspelt?)");
  }
}

nlohmann::json parse_json_text(const std::string& text, const std::string& source) {
  // nlohmann's parser itself is iterative; the depth it reports counts the enclosing containers.
  const nlohmann::json::parser_callback_t limit_depth = [&](int depth, nlohmann::json::parse_event_t ev, nlohmann::json&) {
    if ((ev == nlohmann::json::parse_event_t::object_start || ev == nlohmann::json::parse_event_t::array_start) &&
        depth >= kMaxJsonDepth)
      throw FieldError(source + ": not valid JSON: nested deeper than " + std::to_string(kMaxJsonDepth) + " levels");
    return true;
  };
  try {
    return nlohmann::json::parse(text, limit_depth);
  } catch (const nlohmann::json::exception& e) {  // syntax errors, number overflow (1e999)
    throw FieldError(source + ": not valid JSON: " + e.what());
  }
}

nlohmann::json read_json_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw FieldError(path + ": cannot open file for reading");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_json_text(ss.str(), path);
}

}  // namespace hydroarm
