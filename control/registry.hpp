#pragma once
// The one registry of controller and estimator kinds: name (as in files and the API), label,
// description, which estimators a controller accepts, and how it is built. The loader, the
// service (GET /api/kinds), the dashboard's menus and the run store all read it; adding a
// controller touches this registry and the controller's own file only.

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "control/controller.hpp"
#include "control/controller_spec.hpp"
#include "model/params.hpp"

namespace hydroarm::control {

enum class EstimatorKind { ls, gradient, tracking_error, none };
enum class ControllerKind { diarc, iarc, darc, baseline };

struct EstimatorInfo {
  EstimatorKind kind;
  std::string name, label, description;
  bool selectable;  // chosen by the user (`estimator`), or implied by a controller kind
};

using ControllerFactory = std::unique_ptr<Controller> (*)(const ControllerSpec& spec, const model::PlantParams& healthy);

struct ControllerInfo {
  ControllerKind kind;
  std::string name, label, description;
  std::vector<EstimatorKind> estimators;  // the selectable estimators it accepts; empty: `implied` only
  EstimatorKind implied;                  // what it estimates with when it accepts none
  ControllerFactory make;
};

const std::vector<ControllerInfo>& controller_kinds();
const std::vector<EstimatorInfo>& estimator_kinds();
const ControllerInfo* find_controller(std::string_view name);  // nullptr when unknown
const EstimatorInfo* find_estimator(std::string_view name);
const EstimatorInfo& info(EstimatorKind k);
std::vector<std::string> controller_names();
std::vector<std::string> selectable_estimator_names();
// True when the controller takes a user-selected estimator (DIARC, IARC).
bool takes_estimator(std::string_view controller);
// True when the controller has parameter estimates (every kind but the baseline).
bool estimates_parameters(std::string_view controller);
// The estimator a run of `controller` with the selected `estimator` really uses, by name:
// the selection for DIARC/IARC, "tracking_error" for DARC, "none" for the baseline.
std::string effective_estimator(std::string_view controller, std::string_view estimator);
// The registry as the dashboard reads it (GET /api/kinds).
nlohmann::json kinds_json();

// The controller of `spec`, built from the nominal model of `healthy` (the plant without faults).
// Throws std::invalid_argument for an unknown kind or an estimator the kind does not take.
std::unique_ptr<Controller> make_controller(const ControllerSpec& spec, const model::PlantParams& healthy);

}  // namespace hydroarm::control
