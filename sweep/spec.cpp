#include "sweep/spec.hpp"

#include <cmath>
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <numbers>
#include <set>

#include "model/json_fields.hpp"
#include "tools/openloop.hpp"

namespace hydroarm::sweep {

using nlohmann::json;
using nlohmann::ordered_json;

namespace {

// Integers a JSON number carries exactly (a double's 53-bit mantissa): the integer draws' bounds.
constexpr double kMaxExactInteger = 9007199254740992.0;  // 2^53

// splitmix64 (Steele, Lea, Flood 2014): a counter-based generator, so member i's draw needs no
// state of members before it; the same on every machine and compiler (std:: distributions are not).
std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// A uniform number in [0, 1) for (seed, axis, member, k): k numbers per draw (normal takes two).
double unit_draw(std::uint64_t seed, std::size_t axis, std::int64_t member, int k) {
  std::uint64_t h = splitmix64(seed);
  h = splitmix64(h ^ static_cast<std::uint64_t>(axis));
  h = splitmix64(h ^ static_cast<std::uint64_t>(member));
  h = splitmix64(h ^ static_cast<std::uint64_t>(k));
  return static_cast<double>(h >> 11) * 0x1.0p-53;  // the top 53 bits: every double in [0, 1) equally spaced
}

json draw(const RandomDraw& d, std::uint64_t seed, std::size_t axis, std::int64_t member) {
  const double u = unit_draw(seed, axis, member, 0);
  if (d.distribution == "uniform") return d.min + u * (d.max - d.min);
  if (d.distribution == "log_uniform") return std::exp(std::log(d.min) + u * (std::log(d.max) - std::log(d.min)));
  if (d.distribution == "normal") {  // Box-Muller; 1 - u in (0, 1]: the log is finite
    const double u2 = unit_draw(seed, axis, member, 1);
    return d.mean + d.std * std::sqrt(-2.0 * std::log(1.0 - u)) * std::cos(2.0 * std::numbers::pi * u2);
  }
  if (d.distribution == "integer") {
    const double n = d.max - d.min + 1.0;
    const double v = std::min(d.max, d.min + std::floor(u * n));
    if (v >= 0) return static_cast<std::uint64_t>(v);
    return static_cast<std::int64_t>(v);
  }
  const std::size_t n = d.values.size();  // choice
  return d.values[std::min(n - 1, static_cast<std::size_t>(u * static_cast<double>(n)))];
}

// "a.b[1].c" -> the JSON pointer /a/b/1/c; a malformed path is refused naming the axis.
json::json_pointer field_pointer(const std::string& field, const std::string& source, const std::string& where) {
  std::string ptr;
  std::size_t i = 0;
  auto bad = [&](const std::string& why) {
    field_error(source, where, "= \"" + field + "\" is not a field path (" + why + "); write keys with dots and array entries as [k], e.g. faults.cylinders[1].friction_factor");
  };
  if (field.empty()) bad("it is empty");
  while (i < field.size()) {
    std::size_t j = i;
    while (j < field.size() && field[j] != '.' && field[j] != '[') ++j;
    if (j == i) bad("an empty key at " + std::to_string(i));
    ptr += '/';  // appending, not "/" + ...: GCC 12 -Wrestrict false positive (PR105329)
    ptr.append(field, i, j - i);
    i = j;
    while (i < field.size() && field[i] == '[') {
      const std::size_t close = field.find(']', i);
      if (close == std::string::npos || close == i + 1 || close - i > 8) bad("an index must be [0] to [9999999]");
      for (std::size_t k = i + 1; k < close; ++k)
        if (field[k] < '0' || field[k] > '9') bad("an index must be digits");
      ptr += '/';
      ptr.append(field, i + 1, close - i - 1);
      i = close + 1;
    }
    if (i < field.size()) {
      if (field[i] != '.') bad("expected '.' or '[' at " + std::to_string(i));
      if (++i == field.size()) bad("it ends with '.'");
    }
  }
  for (char c : ptr)
    if (c == '~') bad("'~' is not allowed");
  for (char c : field) {
    if (c == '/') bad("'/' is not allowed");
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) bad("a control character is not allowed");
  }
  return json::json_pointer(ptr);
}

template <class V> void visit_draw(V& v, RandomDraw& d) {
  v.text("distribution", d.distribution, {"uniform", "log_uniform", "normal", "integer", "choice"});
  const std::string& k = d.distribution;
  if (k == "uniform" || k == "log_uniform" || k == "integer") {
    const double lim = k == "integer" ? kMaxExactInteger : std::numeric_limits<double>::max();
    v.number("min", d.min, {k == "log_uniform" ? 0x1.0p-1022 : -lim, lim}, "");
    v.number("max", d.max, {d.min, lim}, "");
  } else if (k == "normal") {
    v.number("mean", d.mean, {-1e300, 1e300}, "");
    v.number("std", d.std, {0.0, 1e300}, "");
  } else {
    v.raw("values", d.values);
  }
}

}  // namespace

std::int64_t SweepSpec::grid_points() const {
  std::int64_t p = 1;
  for (const Axis& a : axes)
    if (a.is_grid()) p *= static_cast<std::int64_t>(a.values.size());
  return p;
}

namespace {

void read_keep(const json& k, const std::string& source, KeepSpec& keep) {
  if (!k.is_object()) field_error(source, "keep", "= " + k.dump() + " must be an object, e.g. {\"mode\": \"decimated\", \"every\": 10}");
  JsonIn in(k, "keep", source);
  in.text("mode", keep.mode, {"summary", "decimated", "full"});
  if (keep.mode == "decimated") in.optional("every", [&](JsonIn& w) { w.integer("every", keep.every, 1, 1000000); });
  in.finish();
}

RandomDraw read_draw(const json& j, const std::string& source, const std::string& path) {
  if (!j.is_object()) field_error(source, path, "= " + j.dump() + " must be an object with a distribution");
  RandomDraw d;
  JsonIn in(j, path, source);
  visit_draw(in, d);
  in.finish();
  if ((d.distribution == "uniform" || d.distribution == "integer") && !std::isfinite(d.max - d.min))
    field_error(source, path, "max - min = " + format_number(d.max) + " - " + format_number(d.min) + " is not a finite number; draw from a narrower range");
  if (d.distribution == "integer" && (d.min != std::floor(d.min) || d.max != std::floor(d.max)))
    field_error(source, path, "min and max of an integer draw must be integers");
  if (d.distribution == "choice" && (!d.values.is_array() || d.values.empty() || d.values.size() > 10000))
    field_error(source, path + ".values", "= " + d.values.dump().substr(0, 200) + " must be an array of 1 to 10000 values");
  return d;
}

Axis read_axis(const json& j, const std::string& source, const std::string& path, const ordered_json& base) {
  if (!j.is_object()) field_error(source, path, "= " + j.dump().substr(0, 200) + " must be an object {\"field\", \"values\" | \"random\"}");
  Axis a;
  for (auto it = j.begin(); it != j.end(); ++it)
    if (it.key() != "field" && it.key() != "values" && it.key() != "random")
      field_error(source, path + "." + it.key(), "is not a field; allowed: field, values, random");
  if (!j.contains("field") || !j["field"].is_string()) field_error(source, path + ".field", "is missing or not a string; expected a field path such as payload_kg");
  a.field = j["field"].get<std::string>();
  if (j.contains("values") == j.contains("random"))
    field_error(source, path, "must have exactly one of values (a grid) and random (a draw per member)");
  if (j.contains("values")) {
    const json& v = j["values"];
    if (!v.is_array() || v.empty() || v.size() > 100000)
      field_error(source, path + ".values", "= " + v.dump().substr(0, 200) + " must be an array of 1 to 100000 values");
    a.values.assign(v.begin(), v.end());
  } else {
    a.random = read_draw(j["random"], source, path + ".random");
  }
  // The field must be one of the base's, so a typo is refused here, not as 1000 members' errors.
  // Under plant_overrides (a merge patch onto the plant file) a parameter may be new to the base.
  const json::json_pointer p = field_pointer(a.field, source, path + ".field");
  const bool under_plant = a.field.rfind("plant_overrides.", 0) == 0;
  if (a.field == "name") field_error(source, path + ".field", "= \"name\" cannot vary: members are named after the sweep");
  const bool in_base = base.contains(ordered_json::json_pointer(p.to_string()));
  if (!under_plant && !in_base)
    field_error(source, path + ".field", "= \"" + a.field + "\" is not a field of the base experiment (as hydroarm-sim writes it); an optional field must be set in the base first");
  // A new plant parameter is named by keys only: an index would make the array up to it.
  if (under_plant && !in_base && a.field.find('[') != std::string::npos)
    field_error(source, path + ".field", "= \"" + a.field + "\": an array entry under plant_overrides must be in the base's plant_overrides first");
  return a;
}

}  // namespace

SweepSpec sweep_from_json(const json& j, const std::string& source, const std::string& base_dir, bool validate_members) {
  if (!j.is_object()) field_error(source, "(top level)", "must be a JSON object");
  const std::set<std::string> known = {"name", "description", "base", "axes", "members", "seed", "keep"};
  for (auto it = j.begin(); it != j.end(); ++it)
    if (!known.count(it.key())) field_error(source, it.key(), "is not a field; allowed: name, description, base, axes, members, seed, keep");
  SweepSpec s;
  JsonIn in(j, "", source);
  in.text("name", s.name, {});
  in.optional("description", [&](JsonIn& w) { w.text("description", s.description, {}); });
  json base, axes;
  in.raw("base", base);
  in.raw("axes", axes);
  bool members_given = false;
  int members = 1;
  in.optional("members", [&](JsonIn& w) {
    w.integer("members", members, 1, static_cast<int>(kMaxMembers));
    members_given = true;
  });
  in.optional("seed", [&](JsonIn& w) { w.seed("seed", s.seed); });
  in.optional("keep", [&](JsonIn&) { read_keep(j["keep"], source, s.keep); });
  if (s.name.empty() || s.name.size() > 200) field_error(source, "name", "must be 1 to 200 characters");
  if (s.description.size() > 10000) field_error(source, "description", "must be at most 10000 characters");

  if (base.is_string()) {
    if (base_dir.empty()) field_error(source, "base", "must be the experiment object itself here (a file path is read only by hydroarm-sim)");
    s.base = run::load_experiment_file((std::filesystem::path(base_dir) / base.get<std::string>()).string());
  } else if (base.is_object()) {
    try {
      s.base = run::experiment_from_json(base, source);
    } catch (const FieldError& x) {  // "SOURCE: field 'controller' ..." -> "SOURCE: field 'base.controller' ..."
      std::string m = x.what();
      const std::string tag = source + ": field '";
      if (m.rfind(tag, 0) == 0 && m.compare(tag.size(), 12, "(top level)'") != 0) m.insert(tag.size(), "base.");
      else if (m.rfind(tag, 0) == 0) m.replace(tag.size(), 11, "base");
      throw FieldError(m);
    }
  } else {
    field_error(source, "base", "= " + base.dump().substr(0, 200) + " must be an experiment object or a file path");
  }
  s.base.name = s.name;
  s.base_json = run::to_json(s.base);

  if (!axes.is_array() || axes.size() > 32) field_error(source, "axes", "must be an array of 0 to 32 axes");
  std::set<std::string> fields;
  for (std::size_t k = 0; k < axes.size(); ++k) {
    const std::string path = "axes[" + std::to_string(k) + "]";
    Axis a = read_axis(axes[k], source, path, s.base_json);
    if (!fields.insert(field_pointer(a.field, source, path).to_string()).second)
      field_error(source, path + ".field", "= \"" + a.field + "\" is an earlier axis's field too");
    s.axes.push_back(std::move(a));
  }
  // P grid points; members = P x replicas.
  long double p = 1;
  for (const Axis& a : s.axes)
    if (a.is_grid()) p *= static_cast<long double>(a.values.size());
  if (p > static_cast<long double>(kMaxMembers))
    field_error(source, "axes", "make " + format_number(static_cast<double>(p)) + " grid points; at most " + std::to_string(kMaxMembers) + " members");
  const std::int64_t points = s.grid_points();
  const bool any_random = std::any_of(s.axes.begin(), s.axes.end(), [](const Axis& a) { return !a.is_grid(); });
  if (!members_given && any_random) field_error(source, "members", "is missing; a random axis needs the number of members (a multiple of the " + std::to_string(points) + " grid points)");
  s.members = members_given ? members : points;
  if (s.members % points != 0)
    field_error(source, "members", "= " + std::to_string(s.members) + " must be a multiple of the grid's " + std::to_string(points) +
                                       " points (each point gets members / points replicas)");
  if (!any_random && s.members != points)
    field_error(source, "members", "= " + std::to_string(s.members) + " repeats identical members: without a random axis it must be the grid's " +
                                       std::to_string(points) + " points (or leave it out)");
  if (validate_members) check_members(s, source);
  return s;
}

double check_members(const SweepSpec& s, const std::string& source) {
  double seconds = 0.0;
  for (std::int64_t i = 0; i < s.members; ++i) {
    const run::Experiment e = member_experiment(s, i);
    seconds += e.duration_s;
    if (s.keep.sample_every() > 0) try {  // kept samples are on samples.csv's 1 ms grid
        tools::control_periods_per_sample(run::plant_params_for(e, "member").integration.control_period_s);
      } catch (const std::invalid_argument& x) {
        field_error(source, "keep", "= " + to_json(s)["keep"].dump() + " keeps samples, but member " + std::to_string(i) + "'s " +
                                        x.what() + "; keep {\"mode\": \"summary\"} or change the axis");
      }
  }
  return seconds;
}

SweepSpec load_sweep_file(const std::string& path, bool validate_members) {
  const std::filesystem::path dir = std::filesystem::path(path).parent_path();
  return sweep_from_json(read_json_file(path), path, dir.empty() ? std::string(".") : dir.string(), validate_members);
}

ordered_json to_json(const SweepSpec& s) {
  ordered_json j = ordered_json::object();
  j["name"] = s.name;
  if (!s.description.empty()) j["description"] = s.description;
  j["base"] = s.base_json;
  ordered_json axes = ordered_json::array();
  for (const Axis& a : s.axes) {
    ordered_json x = {{"field", a.field}};
    if (a.is_grid()) {
      x["values"] = ordered_json::parse(json(a.values).dump());
    } else {
      const RandomDraw& d = *a.random;
      ordered_json r = {{"distribution", d.distribution}};
      if (d.distribution == "normal") {
        r["mean"] = d.mean;
        r["std"] = d.std;
      } else if (d.distribution == "choice") {
        r["values"] = ordered_json::parse(d.values.dump());
      } else {
        r["min"] = d.min;
        r["max"] = d.max;
      }
      x["random"] = std::move(r);
    }
    axes.push_back(std::move(x));
  }
  j["axes"] = std::move(axes);
  j["members"] = s.members;
  j["seed"] = s.seed;
  j["keep"] = s.keep.mode == "decimated" ? ordered_json{{"mode", s.keep.mode}, {"every", s.keep.every}} : ordered_json{{"mode", s.keep.mode}};
  return j;
}

std::string sweep_id(const SweepSpec& s) {
  // FNV-1a 64 of the canonical file: stable across builds and machines.
  std::uint64_t h = 0xcbf29ce484222325ULL;
  for (unsigned char c : to_json(s).dump()) {
    h ^= c;
    h *= 0x100000001b3ULL;
  }
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

ordered_json member_axes(const SweepSpec& s, std::int64_t i) {
  if (i < 0 || i >= s.members)
    throw std::out_of_range("member " + std::to_string(i) + " is out of range; the sweep has members 0 to " + std::to_string(s.members - 1));
  const std::int64_t replicas = s.members / s.grid_points();
  std::int64_t cell = i / replicas;  // the grid point, the last grid axis varying fastest
  std::vector<std::size_t> pick(s.axes.size(), 0);
  for (std::size_t k = s.axes.size(); k-- > 0;)
    if (s.axes[k].is_grid()) {
      const auto n = static_cast<std::int64_t>(s.axes[k].values.size());
      pick[k] = static_cast<std::size_t>(cell % n);
      cell /= n;
    }
  ordered_json out = ordered_json::object();
  for (std::size_t k = 0; k < s.axes.size(); ++k) {
    const Axis& a = s.axes[k];
    const json v = a.is_grid() ? a.values[pick[k]] : draw(*a.random, s.seed, k, i);
    out[a.field] = ordered_json::parse(v.dump());
  }
  return out;
}

ordered_json member_json(const SweepSpec& s, std::int64_t i) {
  ordered_json e = s.base_json;
  const ordered_json axes = member_axes(s, i);
  for (auto it = axes.begin(); it != axes.end(); ++it) {
    try {
      e[ordered_json::json_pointer(field_pointer(it.key(), "sweep", "axes").to_string())] = it.value();
    } catch (const nlohmann::json::exception&) {  // under plant_overrides: a key below a value that is not an object
      field_error("member " + std::to_string(i), it.key(), "cannot be set: a part of the path before it is not an object in the base");
    }
  }
  return e;
}

run::Experiment member_experiment(const SweepSpec& s, std::int64_t i) {
  const ordered_json e = member_json(s, i);
  try {
    return run::experiment_from_json(json::parse(e.dump()), "member " + std::to_string(i));
  } catch (const FieldError& x) {
    // Named as the spec's axis that set the refused field when one did ("axes[1].values"), so a
    // caller pointing at the request's field points at the value to change.
    const std::string m = x.what(), tag = ": field '";
    const auto at = m.find(tag);
    const std::string refused = at == std::string::npos ? "" : m.substr(at + tag.size(), m.find('\'', at + tag.size()) - at - tag.size());
    for (std::size_t k = 0; k < s.axes.size(); ++k) {
      const std::string& f = s.axes[k].field;
      const std::string rel = f.rfind("plant_overrides.", 0) == 0 ? f.substr(16) : f;  // the plant file names its own paths
      if (!refused.empty() && (refused == f || refused == rel || refused.rfind(rel + ".", 0) == 0 || refused.rfind(rel + "[", 0) == 0))
        field_error("sweep", "axes[" + std::to_string(k) + "]." + (s.axes[k].is_grid() ? "values" : "random"),
                    "gives member " + std::to_string(i) + " a value its experiment refuses: " + m + " (member " + std::to_string(i) +
                        "'s axes: " + member_axes(s, i).dump() + ")");
    }
    throw FieldError(m + " (member " + std::to_string(i) + "'s axes: " + member_axes(s, i).dump() + ")");
  }
}

}  // namespace hydroarm::sweep
