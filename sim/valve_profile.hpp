#pragma once
// Open-loop valve command profiles: CSV with header `t_s,u1,u2,u3`, normalized spool commands
// in [-1, 1], strictly increasing times >= 0, each row held until the next (zero-order hold).
// Before the first row the valves are closed (u = 0).

#include <string>
#include <vector>

#include "model/arm_kinematics.hpp"

namespace hydroarm::sim {

using namespace hydroarm::model;  // sim is built on the model's parameters and relations

struct ValveProfile {
  std::vector<double> t_s;
  std::vector<Vec3> u;
  Vec3 at(double t_s) const;  // held value at time t
};

// Throws hydroarm::FieldError "FILE:LINE: column NAME = VALUE ..." on any bad line.
ValveProfile parse_valve_profile(const std::string& text, const std::string& source);
ValveProfile load_valve_profile(const std::string& path);

}  // namespace hydroarm::sim
