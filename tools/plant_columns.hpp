#pragma once
// The plant's columns of samples.csv (true values, SI units) shared by `openloop` and `run`.

#include <string>
#include <vector>

#include "sim/plant.hpp"

namespace hydroarm::tools {

std::vector<std::string> plant_columns();  // t_s, q*_rad, qd*_rad_s, x*_m, p1_*_pa, p2_*_pa, xv*, u*
void append_plant_values(const sim::GroundTruth& truth, std::vector<double>& row);

}  // namespace hydroarm::tools
