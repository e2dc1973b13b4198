#include "sim/valve_profile.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>

#include "model/json_fields.hpp"

namespace hydroarm::sim {

namespace {
std::string trim(std::string s) {
  const auto b = s.find_first_not_of(" \t\r");
  const auto e = s.find_last_not_of(" \t\r");
  return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(trim(cell));
  if (!line.empty() && line.back() == ',') out.push_back("");
  return out;
}
}  // namespace

Vec3 ValveProfile::at(double t) const {
  const auto it = std::upper_bound(t_s.begin(), t_s.end(), t + 1e-12);  // rows at t apply at t
  if (it == t_s.begin()) return Vec3::Zero();
  return u[static_cast<std::size_t>(it - t_s.begin()) - 1];
}

ValveProfile parse_valve_profile(const std::string& text, const std::string& source) {
  static const char* kCols[4] = {"t_s", "u1", "u2", "u3"};
  std::stringstream in(text);
  std::string line;
  int line_no = 0;
  bool header = false;
  ValveProfile p;
  auto fail = [&](const std::string& what) { throw FieldError(source + ":" + std::to_string(line_no) + ": " + what); };
  while (std::getline(in, line)) {
    ++line_no;
    const std::string t = trim(line);
    if (t.empty()) continue;
    const auto cells = split(t);
    if (!header) {
      if (cells.size() != 4 || cells[0] != "t_s" || cells[1] != "u1" || cells[2] != "u2" || cells[3] != "u3")
        fail("header is \"" + t + "\"; expected \"t_s,u1,u2,u3\"");
      header = true;
      continue;
    }
    if (cells.size() != 4) fail("has " + std::to_string(cells.size()) + " columns; expected 4 (t_s,u1,u2,u3)");
    double v[4];
    for (int c = 0; c < 4; ++c) {
      const std::string& s = cells[c];
      const auto r = std::from_chars(s.data(), s.data() + s.size(), v[c]);
      if (s.empty() || r.ec != std::errc() || r.ptr != s.data() + s.size())
        fail(std::string("column ") + kCols[c] + " = \"" + s + "\" is not a number");
      if (!std::isfinite(v[c])) fail(std::string("column ") + kCols[c] + " = " + s + " is not finite");
    }
    if (v[0] < 0.0) fail("column t_s = " + cells[0] + " is out of range; allowed [0, inf) s");
    if (!p.t_s.empty() && v[0] <= p.t_s.back())
      fail("column t_s = " + cells[0] + " must be greater than the previous row's t_s");
    for (int c = 1; c < 4; ++c)
      if (v[c] < -1.0 || v[c] > 1.0) fail(std::string("column ") + kCols[c] + " = " + cells[c] + " is out of range; allowed [-1, 1]");
    p.t_s.push_back(v[0]);
    p.u.emplace_back(v[1], v[2], v[3]);
  }
  if (!header) throw FieldError(source + ": empty file; expected the header \"t_s,u1,u2,u3\" and rows");
  if (p.t_s.empty()) throw FieldError(source + ": has a header but no rows");
  return p;
}

ValveProfile load_valve_profile(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw FieldError(path + ": cannot open file for reading");
  std::stringstream ss;
  ss << f.rdbuf();
  return parse_valve_profile(ss.str(), path);
}

}  // namespace hydroarm::sim
