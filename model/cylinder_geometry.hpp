#pragma once
// Cylinder kinematics of one joint (design reference section 2; paper Eq. 1, 5: x(q), dx/dq).
//
// The cylinder is pinned at distance a from the joint on the proximal link and b on the
// distal link; the angle between the pins seen from the joint is phi = phi0 + sigma*q:
//   L(q)        = sqrt(a^2 + b^2 - 2ab cos(phi))              pin-to-pin length [m]
//   x(q)        = L(q) - L_min                               displacement, 0..stroke [m]
//   dx/dq       = sigma * ab sin(phi) / L                    moment arm [m/rad]
//   d2x/dq2     = ab cos(phi) / L - (ab sin(phi))^2 / L^3    [m/rad^2]  (sigma^2 = 1)
// Templated on the scalar so that control/ can differentiate through it (Eigen AutoDiff).

#include <cmath>
#include <numbers>

#include "model/params.hpp"

namespace hydroarm::model {

struct CylinderGeometry {
  double a_m;
  double b_m;
  double phi0_rad;  // phi at q = 0
  double sigma;     // +1 or -1
  double l_min_m;   // pin length at x = 0
  double stroke_m;
  double area_cap_m2;  // A1
  double area_rod_m2;  // A2
};

inline double deg_to_rad(double deg) { return deg * std::numbers::pi / 180.0; }

inline CylinderGeometry make_cylinder_geometry(const CylinderParams& c) {
  CylinderGeometry g{};
  g.a_m = c.pin_a_m;
  g.b_m = c.pin_b_m;
  g.phi0_rad = deg_to_rad(c.phi_offset_deg);
  g.sigma = c.direction >= 0 ? 1.0 : -1.0;
  const double phi_x0 = deg_to_rad(c.phi_at_x0_deg);
  g.l_min_m = std::sqrt(g.a_m * g.a_m + g.b_m * g.b_m - 2.0 * g.a_m * g.b_m * std::cos(phi_x0));
  g.stroke_m = c.stroke_m;
  g.area_cap_m2 = std::numbers::pi * c.bore_m * c.bore_m / 4.0;
  g.area_rod_m2 = g.area_cap_m2 - std::numbers::pi * c.rod_m * c.rod_m / 4.0;
  return g;
}

template <class T>
T pin_angle(const CylinderGeometry& g, const T& q) {
  return g.phi0_rad + g.sigma * q;
}

// The pin length, the moment arm and its slope from cos(phi), sin(phi) (the functions below and
// cylinder_kinematics share them: one sine, cosine and square root serve all three).
template <class T>
T pin_length_at(const CylinderGeometry& g, const T& cos_phi) {
  using std::sqrt;
  return sqrt(g.a_m * g.a_m + g.b_m * g.b_m - 2.0 * g.a_m * g.b_m * cos_phi);
}

template <class T>
T moment_arm_at(const CylinderGeometry& g, const T& sin_phi, const T& l) {
  return g.sigma * g.a_m * g.b_m * sin_phi / l;
}

template <class T>
T moment_arm_slope_at(const CylinderGeometry& g, const T& cos_phi, const T& sin_phi, const T& l) {
  const T ab_s = g.a_m * g.b_m * sin_phi;
  return g.a_m * g.b_m * cos_phi / l - ab_s * ab_s / (l * l * l);
}

template <class T>
T pin_length(const CylinderGeometry& g, const T& q) {
  using std::cos;
  return pin_length_at<T>(g, cos(pin_angle(g, q)));
}

template <class T>
T cylinder_x(const CylinderGeometry& g, const T& q) {
  return pin_length(g, q) - g.l_min_m;
}

template <class T>
T cylinder_dx_dq(const CylinderGeometry& g, const T& q) {
  using std::sin;
  return moment_arm_at<T>(g, sin(pin_angle(g, q)), pin_length(g, q));
}

template <class T>
T cylinder_d2x_dq2(const CylinderGeometry& g, const T& q) {
  using std::cos;
  using std::sin;
  const T phi = pin_angle(g, q);
  return moment_arm_slope_at<T>(g, cos(phi), sin(phi), pin_length(g, q));
}

// x, dx/dq and d2x/dq2 at once (the controller needs all three every update), with the
// expressions of the functions above: the same values.
struct CylinderKinematics {
  double x_m;
  double dx_dq_m;     // [m/rad]
  double d2x_dq2_m;   // [m/rad^2]
};

inline CylinderKinematics cylinder_kinematics(const CylinderGeometry& g, double q) {
  const double phi = pin_angle(g, q);
  const double c = std::cos(phi), s = std::sin(phi);
  const double l = pin_length_at(g, c);
  return {l - g.l_min_m, moment_arm_at(g, s, l), moment_arm_slope_at(g, c, s, l)};
}

// Pin angle for a displacement x (inverse of x(q)); valid for 0 <= x <= stroke.
inline double pin_angle_at_x(const CylinderGeometry& g, double x_m) {
  const double l = g.l_min_m + x_m;
  return std::acos((g.a_m * g.a_m + g.b_m * g.b_m - l * l) / (2.0 * g.a_m * g.b_m));
}

// Joint angle at displacement x.
inline double joint_angle_at_x(const CylinderGeometry& g, double x_m) {
  return (pin_angle_at_x(g, x_m) - g.phi0_rad) / g.sigma;
}

struct JointRange {
  double lo_rad;
  double hi_rad;
};

// The joint travel the stroke allows (the end stops are at these angles).
inline JointRange joint_range(const CylinderGeometry& g) {
  const double q0 = joint_angle_at_x(g, 0.0);
  const double q1 = joint_angle_at_x(g, g.stroke_m);
  return q0 < q1 ? JointRange{q0, q1} : JointRange{q1, q0};
}

}  // namespace hydroarm::model
