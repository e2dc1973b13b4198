#pragma once
// What a controller may see of the plant, once per control period: the sensed joint angles
// (encoder-quantized), the filtered-difference joint rates and the noisy chamber pressures
// (the sensor model is sim/sensors.hpp). The plant's truth is never in here.

#include "model/arm_kinematics.hpp"

namespace hydroarm::model {

struct Measurement {
  double t_s = 0.0;
  Vec3 q_rad = Vec3::Zero();
  Vec3 qd_rad_s = Vec3::Zero();
  Vec3 p1_pa = Vec3::Zero();
  Vec3 p2_pa = Vec3::Zero();
};

}  // namespace hydroarm::model
