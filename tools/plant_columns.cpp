#include "tools/plant_columns.hpp"

namespace hydroarm::tools {

std::vector<std::string> plant_columns() {
  std::vector<std::string> c{"t_s"};
  auto add = [&c](const std::string& pre, const std::string& post) {
    for (int i = 1; i <= sim::kJoints; ++i) c.push_back(pre + std::to_string(i) + post);
  };
  add("q", "_rad");
  add("qd", "_rad_s");
  add("x", "_m");
  add("p1_", "_pa");
  add("p2_", "_pa");
  add("xv", "");
  add("u", "");
  return c;
}

void append_plant_values(const sim::GroundTruth& truth, std::vector<double>& row) {
  const sim::PlantState& s = truth.state;
  row.push_back(s.t_s);
  for (const sim::Vec3* v : {&s.q_rad, &s.qd_rad_s, &s.x_m, &s.p1_pa, &s.p2_pa, &s.xv, &s.u})
    for (int i = 0; i < sim::kJoints; ++i) row.push_back((*v)[i]);
}

}  // namespace hydroarm::tools
