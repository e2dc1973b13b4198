#include "control/trajectory.hpp"

#include <cmath>
#include <numbers>

namespace hydroarm::control {

namespace {

// s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7 and its derivatives in tau, clamped.
struct Blend {
  double s, d1, d2, d3;
};
Blend blend7(double tau) {
  if (tau <= 0.0) return {0, 0, 0, 0};
  if (tau >= 1.0) return {1, 0, 0, 0};
  const double t2 = tau * tau, t3 = t2 * tau, t4 = t3 * tau, t5 = t4 * tau, t6 = t5 * tau, t7 = t6 * tau;
  return {35 * t4 - 84 * t5 + 70 * t6 - 20 * t7, 140 * t3 - 420 * t4 + 420 * t5 - 140 * t6,
          420 * t2 - 1680 * t3 + 2100 * t4 - 840 * t5, 840 * tau - 5040 * t2 + 8400 * t3 - 4200 * t4};
}

// Point-to-point progress p(t) in [0, 1] (0 = start end, 1 = far end) and its derivatives.
// Timeline: dwell, move out, dwell, move back, dwell, ... The first dwell lets the
// controller settle and the estimator see a standstill.
Blend p2p_progress(const TrajectorySpec& s, double t) {
  const double period = 2.0 * (s.move_time_s + s.dwell_s);
  const double t_end = s.dwell_s + s.cycles * period;
  if (t < s.dwell_s || t >= t_end) return {0, 0, 0, 0};
  const double tc = std::fmod(t - s.dwell_s, period);
  const double T = s.move_time_s;
  if (tc < T) {
    Blend b = blend7(tc / T);
    return {b.s, b.d1 / T, b.d2 / (T * T), b.d3 / (T * T * T)};
  }
  if (tc < T + s.dwell_s) return {1, 0, 0, 0};
  if (tc < 2 * T + s.dwell_s) {
    Blend b = blend7((tc - T - s.dwell_s) / T);
    return {1 - b.s, -b.d1 / T, -b.d2 / (T * T), -b.d3 / (T * T * T)};
  }
  return {0, 0, 0, 0};
}

}  // namespace

Reference evaluate(const TrajectorySpec& s, double t) {
  Reference r;
  if (s.shape == "sine") {
    const double w = 2.0 * std::numbers::pi * s.frequency_hz;
    const Blend env = s.ramp_s > 0.0 ? [&] {
      Blend b = blend7(t / s.ramp_s);
      const double R = s.ramp_s;
      return Blend{b.s, b.d1 / R, b.d2 / (R * R), b.d3 / (R * R * R)};
    }()
                                     : Blend{1, 0, 0, 0};
    for (int i = 0; i < 3; ++i) {
      const JointMotion& j = s.joints[i];
      r.q[i] = j.center_rad;
      if (!j.move) continue;
      const double ph = w * t + j.phase_deg * std::numbers::pi / 180.0;
      const double sn = std::sin(ph), cs = std::cos(ph);
      // Product rule on env(t) * sin(ph(t)).
      const double f0 = sn, f1 = w * cs, f2 = -w * w * sn, f3 = -w * w * w * cs;
      const double a = j.amplitude_rad;
      r.q[i] += a * env.s * f0;
      r.qd[i] = a * (env.d1 * f0 + env.s * f1);
      r.qdd[i] = a * (env.d2 * f0 + 2 * env.d1 * f1 + env.s * f2);
      r.qddd[i] = a * (env.d3 * f0 + 3 * env.d2 * f1 + 3 * env.d1 * f2 + env.s * f3);
    }
    return r;
  }
  const Blend p = p2p_progress(s, t);
  for (int i = 0; i < 3; ++i) {
    const JointMotion& j = s.joints[i];
    if (!j.move) {
      r.q[i] = j.center_rad;
      continue;
    }
    const double span = 2.0 * j.amplitude_rad;
    r.q[i] = j.center_rad - j.amplitude_rad + span * p.s;
    r.qd[i] = span * p.d1;
    r.qdd[i] = span * p.d2;
    r.qddd[i] = span * p.d3;
  }
  return r;
}

double natural_duration_s(const TrajectorySpec& s) {
  if (s.shape == "sine") return s.ramp_s + s.cycles / s.frequency_hz;
  return s.dwell_s + s.cycles * 2.0 * (s.move_time_s + s.dwell_s);
}

std::vector<Window> dwell_windows(const TrajectorySpec& s, double duration_s) {
  std::vector<Window> w;
  if (s.shape == "sine" || s.dwell_s <= 0.0) return w;
  const double T = s.move_time_s, D = s.dwell_s;
  // Dwells start at 0, then after every move.
  for (double t0 = 0.0, k = 0; t0 < duration_s; ++k) {
    w.push_back({t0, std::min(t0 + D, duration_s)});
    t0 = (k + 1) * (T + D);
  }
  return w;
}

void ReferenceSchedule::change(const TrajectorySpec& next, double t_s) {
  // Segments whose successor's blend is over no longer matter.
  if (segments_.size() > 1 && t_s >= segments_.back().t0_s + segments_.back().blend_s)
    segments_.erase(segments_.begin(), segments_.end() - 1);
  const double blend = next.shape == "sine" ? next.ramp_s : next.move_time_s;
  segments_.push_back({next, t_s, blend});
}

Reference ReferenceSchedule::at(double t_s) const { return at(segments_.size() - 1, t_s); }

Reference ReferenceSchedule::at(std::size_t k, double t) const {
  const Segment& seg = segments_[k];
  const Reference to = evaluate(seg.spec, std::max(0.0, t - seg.t0_s));
  if (k == 0 || t >= seg.t0_s + seg.blend_s) return to;
  const Reference from = at(k - 1, t);
  const double T = seg.blend_s;
  const Blend b = blend7((t - seg.t0_s) / T);
  const double s = b.s, s1 = b.d1 / T, s2 = b.d2 / (T * T), s3 = b.d3 / (T * T * T);
  // q = from + s d with d = to - from; the derivatives by the product rule (Leibniz).
  const Vec3 d = to.q - from.q, d1 = to.qd - from.qd, d2 = to.qdd - from.qdd, d3 = to.qddd - from.qddd;
  Reference r;
  r.q = from.q + s * d;
  r.qd = from.qd + s1 * d + s * d1;
  r.qdd = from.qdd + s2 * d + 2.0 * s1 * d1 + s * d2;
  r.qddd = from.qddd + s3 * d + 3.0 * s2 * d1 + 3.0 * s1 * d2 + s * d3;
  return r;
}

std::vector<Window> ReferenceSchedule::dwell_windows(double duration_s) const {
  std::vector<Window> out;
  for (std::size_t k = 0; k < segments_.size(); ++k) {
    const Segment& seg = segments_[k];
    const double from = seg.t0_s + seg.blend_s;
    const double until = k + 1 < segments_.size() ? segments_[k + 1].t0_s : duration_s;
    for (const Window& w : control::dwell_windows(seg.spec, until - seg.t0_s)) {
      const Window shifted{w.t0_s + seg.t0_s, w.t1_s + seg.t0_s};
      if (shifted.t0_s >= from && shifted.t1_s <= until) out.push_back(shifted);
    }
  }
  return out;
}

}  // namespace hydroarm::control
