#include "sim/ode_arm.hpp"

#include <cmath>
#include <mutex>
#include <stdexcept>

#include <ode/ode.h>

namespace hydroarm::sim {

namespace {

void ensure_ode_for_this_thread() {
  static std::once_flag init;
  std::call_once(init, [] { dInitODE2(0); });
  thread_local bool ready = false;
  if (!ready) {
    if (!dAllocateODEDataForThread(dAllocateMaskAll))
      throw std::runtime_error("ODE: dAllocateODEDataForThread failed");
    ready = true;
  }
}

Vec3 to_vec(const dReal* v) { return {v[0], v[1], v[2]}; }

Mat3 to_mat(const dReal* r) {  // ODE stores 3x4 row-major
  Mat3 m;
  m << r[0], r[1], r[2], r[4], r[5], r[6], r[8], r[9], r[10];
  return m;
}

void set_rotation(dBodyID b, const Mat3& m) {
  dMatrix3 r;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) r[4 * i + j] = m(i, j);
    r[4 * i + 3] = 0.0;
  }
  dBodySetRotation(b, r);
}

// Principal inertia about the COM in the body frame.
void set_mass(dBodyID b, double mass, double ixx, double iyy, double izz) {
  dMass m;
  dMassSetParameters(&m, mass, 0, 0, 0, ixx, iyy, izz, 0, 0, 0);
  dBodySetMass(b, &m);
}

struct WorldDeleter {
  void operator()(dxWorld* w) const { dWorldDestroy(w); }
};
struct ThreadingDeleter {
  void operator()(dxThreadingImplementation* t) const { dThreadingFreeImplementation(t); }
};

}  // namespace

struct OdeArm::Impl {
  ArmParams arm;
  double payload = 0.0;
  // Declaration order matters: the world is destroyed before its threading implementation.
  std::unique_ptr<dxThreadingImplementation, ThreadingDeleter> threading;
  std::unique_ptr<dxWorld, WorldDeleter> world;
  dBodyID body[kJoints]{};
  dJointID hinge[kJoints]{};
  double stick_com_offset = 0.0;  // stick body origin along the stick from its joint [m]

  // Stick + tool + payload as one body: mass, COM offset along the stick, inertia about the COM.
  void apply_stick_mass() {
    const LinkParams& s = arm.stick;
    const double mp = arm.tool_mass_kg + payload;
    const double m = s.mass_kg + mp;
    const double c = (s.mass_kg * s.com_from_joint_m + mp * s.length_m) / m;
    const double d1 = s.com_from_joint_m - c;
    const double d2 = s.length_m - c;
    const double it = s.inertia_transverse_kgm2 + s.mass_kg * d1 * d1 + mp * d2 * d2;
    set_mass(body[2], m, s.inertia_axial_kgm2, it, it);
    stick_com_offset = c;
  }

  Vec3 q() const {
    const Mat3 r0 = to_mat(dBodyGetRotation(body[0]));
    const Mat3 r1 = to_mat(dBodyGetRotation(body[1]));
    const Mat3 r2 = to_mat(dBodyGetRotation(body[2]));
    const Vec3 d1 = r0.transpose() * r1.col(0);
    const Vec3 d2 = r1.transpose() * r2.col(0);
    return {std::atan2(r0(1, 0), r0(0, 0)), std::atan2(d1.z(), d1.x()), std::atan2(d2.z(), d2.x())};
  }

  Vec3 qd() const {
    const Mat3 r0 = to_mat(dBodyGetRotation(body[0]));
    const Vec3 a = r0 * Vec3(0.0, -1.0, 0.0);
    const Vec3 w0 = to_vec(dBodyGetAngularVel(body[0]));
    const Vec3 w1 = to_vec(dBodyGetAngularVel(body[1]));
    const Vec3 w2 = to_vec(dBodyGetAngularVel(body[2]));
    return {w0.z(), (w1 - w0).dot(a), (w2 - w1).dot(a)};
  }
};

OdeArm::OdeArm(const ArmParams& arm, const IntegrationParams& integration, const Vec3& q0, double payload_kg)
    : impl_(std::make_unique<Impl>()) {
  ensure_ode_for_this_thread();
  Impl& s = *impl_;
  s.arm = arm;
  s.payload = payload_kg;
  s.threading.reset(dThreadingAllocateSelfThreadedImplementation());
  s.world.reset(dWorldCreate());
  if (!s.threading || !s.world) throw std::runtime_error("ODE: cannot create world");
  dWorldSetStepThreadingImplementation(s.world.get(), dThreadingImplementationGetFunctions(s.threading.get()),
                                       s.threading.get());
  dWorldSetGravity(s.world.get(), 0, 0, -arm.gravity_m_s2);
  dWorldSetERP(s.world.get(), integration.ode_erp);
  dWorldSetCFM(s.world.get(), integration.ode_cfm);

  for (auto& b : s.body) b = dBodyCreate(s.world.get());
  set_mass(s.body[0], arm.turret.mass_kg, arm.turret.inertia_xx_kgm2, arm.turret.inertia_yy_kgm2,
           arm.turret.inertia_zz_kgm2);
  set_mass(s.body[1], arm.boom.mass_kg, arm.boom.inertia_axial_kgm2, arm.boom.inertia_transverse_kgm2,
           arm.boom.inertia_transverse_kgm2);
  s.apply_stick_mass();
  set_state(q0, Vec3::Zero());

  const ArmFrames f = forward_kinematics(arm, q0);
  const dBodyID parent[kJoints] = {nullptr, s.body[0], s.body[1]};
  for (int i = 0; i < kJoints; ++i) {
    s.hinge[i] = dJointCreateHinge(s.world.get(), nullptr);
    dJointAttach(s.hinge[i], s.body[i], parent[i]);  // body1 = child: positive torque drives +q
    dJointSetHingeAnchor(s.hinge[i], f.joint_origin[i].x(), f.joint_origin[i].y(), f.joint_origin[i].z());
    dJointSetHingeAxis(s.hinge[i], f.joint_axis[i].x(), f.joint_axis[i].y(), f.joint_axis[i].z());
  }
}

OdeArm::~OdeArm() = default;
OdeArm::OdeArm(OdeArm&&) noexcept = default;
OdeArm& OdeArm::operator=(OdeArm&&) noexcept = default;

void OdeArm::set_state(const Vec3& q, const Vec3& qd) {
  Impl& s = *impl_;
  const ArmFrames f = forward_kinematics(s.arm, q);
  Vec3 pos[kJoints] = {f.com[0], f.com[1],
                       f.joint_origin[2] + f.rot[2] * Vec3(s.stick_com_offset, 0.0, 0.0)};
  Vec3 w = Vec3::Zero();
  for (int b = 0; b < kJoints; ++b) {
    w += qd[b] * f.joint_axis[b];
    Vec3 v = Vec3::Zero();
    for (int j = 0; j <= b; ++j) v += qd[j] * f.joint_axis[j].cross(pos[b] - f.joint_origin[j]);
    dBodySetPosition(s.body[b], pos[b].x(), pos[b].y(), pos[b].z());
    set_rotation(s.body[b], f.rot[b]);
    dBodySetLinearVel(s.body[b], v.x(), v.y(), v.z());
    dBodySetAngularVel(s.body[b], w.x(), w.y(), w.z());
  }
}

void OdeArm::set_payload_kg(double payload_kg) {
  Impl& s = *impl_;
  if (payload_kg == s.payload) return;
  dBodyID b = s.body[2];
  const Mat3 r = to_mat(dBodyGetRotation(b));
  const Vec3 p_old = to_vec(dBodyGetPosition(b));
  const Vec3 v_old = to_vec(dBodyGetLinearVel(b));
  const Vec3 w = to_vec(dBodyGetAngularVel(b));
  dVector3 anchor;  // the hinge point as the boom sees it
  dJointGetHingeAnchor2(s.hinge[2], anchor);
  const double c_old = s.stick_com_offset;
  s.payload = payload_kg;
  s.apply_stick_mass();
  const Vec3 p_new = p_old + r * Vec3(s.stick_com_offset - c_old, 0.0, 0.0);
  const Vec3 v_new = v_old + w.cross(p_new - p_old);  // same rigid motion, new reference point
  dBodySetPosition(b, p_new.x(), p_new.y(), p_new.z());
  dBodySetLinearVel(b, v_new.x(), v_new.y(), v_new.z());
  dJointSetHingeAnchor(s.hinge[2], anchor[0], anchor[1], anchor[2]);
}

double OdeArm::payload_kg() const { return impl_->payload; }

void OdeArm::step(const Vec3& tau, double dt_s) {
  ensure_ode_for_this_thread();
  Impl& s = *impl_;
  for (int i = 0; i < kJoints; ++i) dJointAddHingeTorque(s.hinge[i], tau[i]);
  if (!dWorldStep(s.world.get(), dt_s)) throw std::runtime_error("ODE: dWorldStep failed (out of memory)");
}

void OdeArm::set_implicit_damping(const Vec3& c, const Vec3& target) {
  Impl& s = *impl_;
  for (int i = 0; i < kJoints; ++i) {
    if (!(c[i] > 0.0)) {
      dJointSetHingeParam(s.hinge[i], dParamFMax, 0.0);  // no motor row
      continue;
    }
    // The motor row: J v' = Vel - CFM lambda with |lambda| <= FMax (ODE's step, CFM not scaled
    // by the step: lambda is a torque). FMax unbounded in effect: the damper is linear.
    dJointSetHingeParam(s.hinge[i], dParamVel, target[i]);
    dJointSetHingeParam(s.hinge[i], dParamCFM, 1.0 / c[i]);
    dJointSetHingeParam(s.hinge[i], dParamFMax, dInfinity);
  }
}

Vec3 OdeArm::q_rad() const { return impl_->q(); }
Vec3 OdeArm::qd_rad_s() const { return impl_->qd(); }

Vec3 OdeArm::tip_position_m() const {
  const Impl& s = *impl_;
  const Mat3 r = to_mat(dBodyGetRotation(s.body[2]));
  return to_vec(dBodyGetPosition(s.body[2])) +
         r * Vec3(s.arm.stick.length_m - s.stick_com_offset, 0.0, 0.0);
}

}  // namespace hydroarm::sim
