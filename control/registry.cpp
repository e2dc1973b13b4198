#include "control/registry.hpp"

#include <stdexcept>

#include "control/arc.hpp"

namespace hydroarm::control {

namespace {

std::unique_ptr<Controller> make_arc(const ControllerSpec& s, const model::PlantParams& healthy) {
  ArcConfig c;
  c.variant = s.controller;
  c.gains = s.arc;
  c.box = parameter_box(s.parameters);
  c.theta0 = initial_estimate(s.parameters);
  c.estimator = estimator_gains(s);
  c.filter_hz = s.estimation.filter_hz;
  c.filter_zeta = s.estimation.filter_zeta;
  c.coulomb_velocity_m_s = s.parameters.coulomb_velocity_m_s;
  c.safety = s.safety;
  return std::make_unique<ArcController>(healthy.arm, c, healthy.integration.control_period_s);
}

std::unique_ptr<Controller> make_baseline(const ControllerSpec& s, const model::PlantParams& healthy) {
  return std::make_unique<PidController>(make_nominal_arm(healthy.arm), s.baseline, s.safety,
                                         healthy.integration.control_period_s);
}

}  // namespace

// The tables are never destroyed: a run's thread may still read them while the process's static
// objects are destroyed at exit (seen under ASan: fuzz_http's rig thread after exit()).
const std::vector<EstimatorInfo>& estimator_kinds() {
  static const auto* k = new std::vector<EstimatorInfo>{
      {EstimatorKind::ls, "ls", "least squares",
       "Recursive least squares with forgetting on the filtered physical-model regression (Eq. 12-16)", true},
      {EstimatorKind::gradient, "gradient", "gradient",
       "Gradient (constant-gain) adaptation on the filtered physical-model regression (Eq. 12-16)", true},
      {EstimatorKind::tracking_error, "tracking_error", "tracking error",
       "Adapted from the tracking error (tau = phi_2^T z2 with projection): DARC's direct adaptation", false},
      {EstimatorKind::none, "none", "none", "No parameter estimates (the fixed-gain baseline)", false},
  };
  return *k;
}

const std::vector<ControllerInfo>& controller_kinds() {
  static const auto* k = new std::vector<ControllerInfo>{
      {ControllerKind::diarc, "diarc", "DIARC",
       "Integrated direct/indirect adaptive robust control: physical-model estimates in step 1, a direct "
       "correction of the step-2 parameters (the paper's design)",
       {EstimatorKind::ls, EstimatorKind::gradient}, EstimatorKind::ls, make_arc},
      {ControllerKind::iarc, "iarc", "IARC",
       "Indirect adaptive robust control: the physical-model estimates throughout, no direct correction",
       {EstimatorKind::ls, EstimatorKind::gradient}, EstimatorKind::ls, make_arc},
      {ControllerKind::darc, "darc", "DARC (direct)",
       "Direct adaptive robust control: parameters adapted from the tracking error (the paper's comparison)",
       {}, EstimatorKind::tracking_error, make_arc},
      {ControllerKind::baseline, "baseline", "PID baseline",
       "PID on cylinder displacement with optional velocity feed-forward: what adaptive robust control is "
       "compared with",
       {}, EstimatorKind::none, make_baseline},
  };
  return *k;
}

const ControllerInfo* find_controller(std::string_view name) {
  for (const auto& c : controller_kinds())
    if (c.name == name) return &c;
  return nullptr;
}

const EstimatorInfo* find_estimator(std::string_view name) {
  for (const auto& e : estimator_kinds())
    if (e.name == name) return &e;
  return nullptr;
}

const EstimatorInfo& info(EstimatorKind k) {
  for (const auto& e : estimator_kinds())
    if (e.kind == k) return e;
  throw std::logic_error("estimator kind missing from the registry");
}

std::vector<std::string> controller_names() {
  std::vector<std::string> v;
  for (const auto& c : controller_kinds()) v.push_back(c.name);
  return v;
}

std::vector<std::string> selectable_estimator_names() {
  std::vector<std::string> v;
  for (const auto& e : estimator_kinds())
    if (e.selectable) v.push_back(e.name);
  return v;
}

bool takes_estimator(std::string_view controller) {
  const ControllerInfo* c = find_controller(controller);
  return c && !c->estimators.empty();
}

bool estimates_parameters(std::string_view controller) {
  const ControllerInfo* c = find_controller(controller);
  return c && !(c->estimators.empty() && c->implied == EstimatorKind::none);
}

std::string effective_estimator(std::string_view controller, std::string_view estimator) {
  const ControllerInfo* c = find_controller(controller);
  if (!c) return std::string(estimator);
  if (c->estimators.empty()) return info(c->implied).name;
  return std::string(estimator);
}

nlohmann::json kinds_json() {
  nlohmann::json est = nlohmann::json::array(), ctl = nlohmann::json::array();
  for (const auto& e : estimator_kinds())
    est.push_back({{"name", e.name}, {"label", e.label}, {"description", e.description}, {"selectable", e.selectable}});
  for (const auto& c : controller_kinds()) {
    nlohmann::json accepts = nlohmann::json::array();
    for (EstimatorKind k : c.estimators) accepts.push_back(info(k).name);
    ctl.push_back({{"name", c.name},
                   {"label", c.label},
                   {"description", c.description},
                   {"estimators", accepts},
                   {"implied_estimator", c.estimators.empty() ? nlohmann::json(info(c.implied).name) : nlohmann::json(nullptr)}});
  }
  return {{"controllers", ctl}, {"estimators", est}};
}

std::unique_ptr<Controller> make_controller(const ControllerSpec& spec, const model::PlantParams& healthy) {
  const ControllerInfo* c = find_controller(spec.controller);
  if (!c) throw std::invalid_argument("controller = \"" + spec.controller + "\" is not a controller kind");
  return c->make(spec, healthy);
}

}  // namespace hydroarm::control
