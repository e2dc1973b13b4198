#pragma once
// A sweep spec (issue 14): a base experiment, axes over any of its fields, the number of
// members and what to keep of each. Strict like the experiment files: an unknown field or a bad
// value fails naming the field, the value and the allowed range.
//
// Members: the grid axes (each a list of values) form a Cartesian product of P points, the first
// axis varying slowest. `members` = P x R: member i is grid point i / R, replica i % R, and each
// random axis draws its value for member i from a counter-based generator seeded by (seed, axis,
// i). So member i is a pure function of the spec and i: any member can be rerun alone, on any
// machine, in any order.
//
// An axis `field` is a path into the experiment file as to_json writes it, dots between keys and
// [k] for array entries: "payload_kg", "seed", "estimator", "faults.cylinders[1].friction_factor",
// "arc.k_s_1_s[0]", "trajectory.joints[0].amplitude_rad". It must name a field the base has (or,
// under plant_overrides, a plant parameter); each member's file is then read by the experiment
// parser, so its value is checked as any experiment's is.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "run/experiment.hpp"

namespace hydroarm::sweep {

// A random draw (per member): uniform [min, max], log_uniform [min, max] (min > 0), normal
// (mean, std), integer uniform in [min, max], or choice (one of `values`, equally likely).
struct RandomDraw {
  std::string distribution = "uniform";  // uniform | log_uniform | normal | integer | choice
  double min = 0.0, max = 1.0;           // uniform, log_uniform, integer
  double mean = 0.0, std = 1.0;          // normal
  nlohmann::json values = nlohmann::json::array();  // choice
};

struct Axis {
  std::string field;                     // the path (see above)
  std::vector<nlohmann::json> values;    // grid: the values, in order (at least one)
  std::optional<RandomDraw> random;      // random: a draw per member (then `values` is empty)
  bool is_grid() const { return !random.has_value(); }
};

// What each member keeps besides its config, status and summary.
struct KeepSpec {
  std::string mode = "summary";  // summary | decimated | full
  int every = 10;                // decimated: every N-th sample (and the last)
  // The sample decimation relative to the control rate: 0 none kept.
  int sample_every() const { return mode == "summary" ? 0 : mode == "full" ? 1 : every; }
};

struct SweepSpec {
  std::string name;
  std::string description;
  run::Experiment base;                // the base experiment, parsed
  nlohmann::ordered_json base_json;    // the base as to_json writes it (what axes patch)
  std::vector<Axis> axes;
  std::int64_t members = 1;            // grid points x replicas
  std::uint64_t seed = 1;              // the random axes' seed
  KeepSpec keep;
  std::int64_t grid_points() const;    // P (1 without grid axes)
};

inline constexpr std::int64_t kMaxMembers = 1000000;

// `base` in the file: a path (relative to the spec file's directory; needs base_dir) or the
// experiment object itself (the server accepts only that). `validate_members`: read every
// member's experiment now (a bad grid value or draw fails before any member runs).
SweepSpec sweep_from_json(const nlohmann::json& j, const std::string& source, const std::string& base_dir = "",
                          bool validate_members = true);
SweepSpec load_sweep_file(const std::string& path, bool validate_members = true);
// Reads every member's experiment as a run would (validate_members does this): a bad grid value
// or draw throws naming the member and its axis, and kept samples need a control period on the
// 1 ms grid (field `keep`). Returns the members' simulated seconds in all.
double check_members(const SweepSpec& s, const std::string& source);
// The spec with its base inline (what a sweep directory keeps as sweep.json): reading it back
// gives the same members.
nlohmann::ordered_json to_json(const SweepSpec& s);
// The sweep's id: 16 hex digits of a hash of to_json(s). The same spec, the same id (import keys
// members by it and their index).
std::string sweep_id(const SweepSpec& s);

// Member i's axis values, {field: value} in axis order.
nlohmann::ordered_json member_axes(const SweepSpec& s, std::int64_t i);
// Member i's experiment file (the base with its axis values set) and the experiment read from
// it. Throws FieldError naming the member, the axis field and the value when it is refused.
nlohmann::ordered_json member_json(const SweepSpec& s, std::int64_t i);
run::Experiment member_experiment(const SweepSpec& s, std::int64_t i);

}  // namespace hydroarm::sweep
