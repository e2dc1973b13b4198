#pragma once
// Time integration of one actuator's fluid and spool (the relations are model/hydraulics.hpp).

#include "model/hydraulics.hpp"

namespace hydroarm::sim {

using namespace hydroarm::model;  // sim is built on the model's parameters and relations

// One RK4 step of length h_s with the piston moving at constant velocity xdot from x0
// (the mechanics are held over a rigid-body step). Applies the spool travel limit and the
// cavitation floor after the step.
ActuatorState actuator_rk4_step(const ActuatorModel& m, const HydraulicParams& h, const ActuatorState& s,
                                double x0_m, double xdot_m_s, double u, double h_s);

}  // namespace hydroarm::sim
