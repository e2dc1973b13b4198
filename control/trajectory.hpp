#pragma once
// Desired joint trajectories q_d(t) with q_d', q_d'', q_d''' (step 2 of DIARC needs the third
// derivative: the calculable part of dP_Ld/dt contains dq_d''/dt).
//
// Shapes (per joint: hold at a fixed angle, or move):
//   point_to_point  back and forth between center - amplitude and center + amplitude: each
//                   move follows s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7
//                   (tau = t / move_time; zero velocity, acceleration and jerk at both ends, so
//                   q_d is C^3), then dwells; `cycles` round trips, then holds at the start.
//                   The paper's swing motion (design reference section 7).
//   sine            center + amplitude * w(t) * sin(2 pi f t + phase), w a C^3 ramp over ramp_s.
//   coordinated     point_to_point with every joint moving together (each its own amplitude).
// A trajectory starts at rest at q_d(0) (center - amplitude for moving point-to-point joints).

#include <array>
#include <string>
#include <vector>

#include "control/nominal_model.hpp"

namespace hydroarm::control {

struct JointMotion {
  bool move = false;       // false: held at center_rad
  double center_rad = 0.0;
  double amplitude_rad = 0.0;
  double phase_deg = 0.0;  // sine only
};

struct TrajectorySpec {
  std::string shape = "point_to_point";  // point_to_point | sine | coordinated
  double move_time_s = 2.0;
  double dwell_s = 1.0;
  int cycles = 10;
  double frequency_hz = 0.25;  // sine
  double ramp_s = 2.0;         // sine
  std::array<JointMotion, 3> joints{};
};

struct Reference {
  Vec3 q = Vec3::Zero();
  Vec3 qd = Vec3::Zero();
  Vec3 qdd = Vec3::Zero();
  Vec3 qddd = Vec3::Zero();
};

Reference evaluate(const TrajectorySpec& spec, double t_s);

// The run length the spec implies: point_to_point / coordinated: cycles * 2 (move + dwell)
// plus an initial dwell; sine: ramp + cycles / frequency.
double natural_duration_s(const TrajectorySpec& spec);

// The dwell windows (both ends), for endpoint error statistics: [start, end) pairs.
struct Window {
  double t0_s, t1_s;
};
std::vector<Window> dwell_windows(const TrajectorySpec& spec, double duration_s);

// The reference of a run whose trajectory may change mid-run. Each change starts the new
// trajectory at the change instant (its own time origin) and blends into it from the reference
// that was running, over the new trajectory's move_time_s (sine: ramp_s), with the C^3 step s
// above: q_d = q_old + s(tau) (q_new - q_old), derivatives by the product rule, so q_d stays C^3
// through the change (the controller's step 2 needs q_d'''). A change during a blend blends from
// the blend.
class ReferenceSchedule {
 public:
  explicit ReferenceSchedule(const TrajectorySpec& first) { segments_.push_back({first, 0.0, 0.0}); }
  void change(const TrajectorySpec& next, double t_s);
  Reference at(double t_s) const;
  const TrajectorySpec& current() const { return segments_.back().spec; }
  // Dwell windows from now on: each segment's own (shifted to its origin), from the end of its
  // blend to the next change; for the end-point error statistics.
  std::vector<Window> dwell_windows(double duration_s) const;

 private:
  struct Segment {
    TrajectorySpec spec;
    double t0_s, blend_s;
  };
  Reference at(std::size_t k, double t_s) const;
  std::vector<Segment> segments_;
};

template <class V> void visit_fields(V& v, JointMotion& j) {
  v.flag("move", j.move);
  v.number("center_rad", j.center_rad, {-3.2, 3.2}, "rad");
  v.number("amplitude_rad", j.amplitude_rad, {0.0, 2.0}, "rad");
  v.number("phase_deg", j.phase_deg, {-360.0, 360.0}, "deg");
}
template <class V> void visit_fields(V& v, TrajectorySpec& s) {
  v.text("shape", s.shape, {"point_to_point", "sine", "coordinated"});
  v.number("move_time_s", s.move_time_s, {0.1, 100.0}, "s");
  v.number("dwell_s", s.dwell_s, {0.0, 100.0}, "s");
  v.integer("cycles", s.cycles, 1, 100000);
  v.number("frequency_hz", s.frequency_hz, {0.001, 20.0}, "Hz");
  v.number("ramp_s", s.ramp_s, {0.0, 100.0}, "s");
  v.array("joints", s.joints);
}

}  // namespace hydroarm::control
