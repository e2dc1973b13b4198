// What the controller may know, and live changes against timed events (issue 10):
//  - the controller is built from the healthy plant only: a fault written in the experiment file,
//    the same fault set live before the first tick and the same fault as an event at t = 0 give
//    identical samples, bit for bit, for every fault kind;
//  - every kind of live change has a timed-event form that applies at the same tick boundary, so
//    a run with live changes replays exactly from a file.

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "run/closed_loop.hpp"
#include "model/json_fields.hpp"

namespace hydroarm {
namespace {

using nlohmann::json;

run::Experiment swing(double duration_s) {
  auto e = run::load_experiment_file(std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json");
  e.duration_s = duration_s;
  return e;
}

// Every sample row of a run; `before_first_tick` runs on the loop before its first step.
std::vector<std::vector<double>> rows_of(const run::Experiment& e,
                                         const std::function<void(run::ClosedLoop&)>& before_first_tick = {},
                                         const std::function<void(run::ClosedLoop&, long)>& each_tick = {}) {
  run::ClosedLoop loop(e, "test");
  if (before_first_tick) before_first_tick(loop);
  std::vector<std::vector<double>> rows;
  std::vector<double> row;
  run::flatten_sample(e, loop.sample(), row);
  rows.push_back(row);
  long k = 0;
  while (!loop.finished()) {
    if (each_tick) each_tick(loop, k);
    loop.step();
    ++k;
    run::flatten_sample(e, loop.sample(), row);
    rows.push_back(row);
  }
  return rows;
}

// Bit-for-bit equality (NaN columns included), naming the first differing sample and column.
void expect_identical(const std::vector<std::vector<double>>& a, const std::vector<std::vector<double>>& b,
                      const std::vector<std::string>& cols, const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (std::size_t k = 0; k < a.size(); ++k) {
    ASSERT_EQ(a[k].size(), b[k].size()) << what;
    for (std::size_t c = 0; c < a[k].size(); ++c)
      if (std::memcmp(&a[k][c], &b[k][c], sizeof(double)) != 0) {
        ADD_FAILURE() << what << ": sample " << k << " column " << cols[c] << ": " << a[k][c] << " vs " << b[k][c];
        return;
      }
  }
}

struct FaultCase {
  const char* name;
  run::PlantFaults faults;
};

std::vector<FaultCase> fault_cases() {
  std::vector<FaultCase> v;
  run::PlantFaults f;
  f.friction_factor = 2.0;
  v.push_back({"friction_factor", f});
  f = {};
  f.internal_leakage_factor = 50.0;
  v.push_back({"internal_leakage_factor", f});
  f = {};
  f.bulk_modulus_factor = 0.5;  // the issue's case: valve commands differed by up to 0.17
  v.push_back({"bulk_modulus_factor", f});
  f = {};
  f.supply_pressure_factor = 0.7;  // and 0.043 here
  v.push_back({"supply_pressure_factor", f});
  return v;
}

TEST(WhatTheControllerKnows, AFaultInTheFileLiveOrAsAnEventAtZeroGivesIdenticalSamples) {
  const double duration = 2.0;  // the first move of the swing and its dwell: every fault acts
  for (const FaultCase& fc : fault_cases()) {
    run::Experiment in_file = swing(duration);
    in_file.faults = fc.faults;
    run::Experiment healthy = swing(duration);
    run::Experiment as_event = swing(duration);
    run::Event ev;
    ev.t_s = 0.0;
    ev.change.faults = fc.faults;
    as_event.events = {ev};
    const auto cols = run::sample_columns(in_file);
    const auto a = rows_of(in_file);
    const auto b = rows_of(healthy, [&](run::ClosedLoop& l) { l.set_faults(fc.faults); });
    const auto c = rows_of(as_event);
    expect_identical(a, b, cols, std::string(fc.name) + ": file vs live before the first tick");
    expect_identical(a, c, cols, std::string(fc.name) + ": file vs event at t = 0");
    // And the fault does act on the plant (so the equality above is not vacuous).
    const auto h = rows_of(healthy);
    double max_diff = 0.0;
    for (std::size_t k = 0; k < h.size(); ++k)
      for (std::size_t col = 0; col < h[k].size(); ++col)
        if (cols[col].rfind("p1_", 0) == 0) max_diff = std::max(max_diff, std::abs(h[k][col] - a[k][col]));
    EXPECT_GT(max_diff, 1e3) << fc.name << ": the fault changes the chamber pressures by more than 1 kPa";
  }
}

TEST(WhatTheControllerKnows, TheControllerIsBuiltFromTheHealthyPlant) {
  // The first valve command of a faulted run is the healthy run's: at t = 0 both see the same
  // measurement, so a controller that knew the fault would answer differently.
  for (const FaultCase& fc : fault_cases()) {
    run::Experiment faulted = swing(0.002);
    faulted.faults = fc.faults;
    run::ClosedLoop f(faulted, "test"), h(swing(0.002), "test");
    f.step();
    h.step();
    EXPECT_EQ(f.sample().u, h.sample().u) << fc.name;
    EXPECT_NE(f.plant_params().arm.hydraulics.bulk_modulus_pa * f.plant_params().arm.hydraulics.supply_pressure_pa *
                  f.plant_params().arm.actuators[0].cylinder.viscous_friction_n_s_m *
                  f.plant_params().arm.actuators[0].cylinder.internal_leakage_m3_s_pa,
              h.plant_params().arm.hydraulics.bulk_modulus_pa * h.plant_params().arm.hydraulics.supply_pressure_pa *
                  h.plant_params().arm.actuators[0].cylinder.viscous_friction_n_s_m *
                  h.plant_params().arm.actuators[0].cylinder.internal_leakage_m3_s_pa)
        << fc.name << ": the plant is faulted";
  }
}

TEST(TimedEvents, EveryKindOfLiveChangeReplaysExactlyAsAFileEvent) {
  // Live changes at chosen ticks, and the same changes as the events the rig stores them as
  // (ClosedLoop::apply's report), replayed from a file: identical samples.
  const run::Experiment base = swing(3.0);
  run::LiveChange c1;  // 0.5 s: payload, faults, gains
  c1.payload_kg = 12.5;
  run::PlantFaults f;
  f.friction_factor = 1.5;
  c1.faults = f;
  control::ArcGains g = base.arc;
  g.k1_1_s = {40.0, 30.0, 30.0};
  c1.gains = g;
  run::LiveChange c2;  // 1.2 s: estimator and trajectory
  c2.estimator = "gradient";
  control::TrajectorySpec t = base.trajectory;
  t.move_time_s = 1.5;
  c2.trajectory = t;
  run::LiveChange c3;  // 2.0 s: the controller, then back at 2.5 s
  c3.controller = "darc";
  run::LiveChange c4;
  c4.controller = "diarc";
  json recorded = json::array();
  const auto live = rows_of(base, {}, [&](run::ClosedLoop& l, long k) {
    const run::LiveChange* c = k == 500 ? &c1 : k == 1200 ? &c2 : k == 2000 ? &c3 : k == 2500 ? &c4 : nullptr;
    if (!c) return;
      l.apply(*c, [&](const std::string& kind, const json& data, bool applied) {
      ASSERT_TRUE(applied) << kind << ": " << data.dump();
      recorded.push_back(run::event_file_json(kind, l.sample().t_s, data));  // as the service replays
    });
  });
  // The replay file: the experiment with the recorded changes as its events.
  json file = json::parse(run::to_json(base).dump());
  file["events"] = recorded;
  const run::Experiment replay = run::experiment_from_json(file, "replay");
  ASSERT_EQ(replay.events.size(), 7u);  // payload, faults, gains, trajectory, estimator, controller x2
  const auto replayed = rows_of(replay);
  expect_identical(live, replayed, run::sample_columns(base), "live changes vs their replay");
  // The changes did act: the replay is not the unchanged run.
  const auto plain = rows_of(base);
  EXPECT_NE(plain.back(), replayed.back());
}

TEST(TimedEvents, EventsAreStrictAndMergeOntoTheRunningValues) {
  json e = json::parse(run::to_json(swing(3.0)).dump());
  auto expect_error = [&](const json& events, const std::string& field) {
    json f = e;
    f["events"] = events;
    try {
      run::experiment_from_json(f, "exp.json");
      ADD_FAILURE() << "accepted: " << events.dump();
    } catch (const FieldError& err) {
      EXPECT_NE(std::string(err.what()).find("'" + field + "'"), std::string::npos) << err.what();
    }
  };
  expect_error(json::parse(R"([{"t_s": 1}])"), "events[0]");  // changes nothing
  expect_error(json::parse(R"([{"t_s": 1, "gains": {"k1_1_s": [1, 2]}}])"), "events[0].gains.k1_1_s");
  expect_error(json::parse(R"([{"t_s": 1, "faults": {"bulk_modulus_factor": 3}}])"), "events[0].faults.bulk_modulus_factor");
  expect_error(json::parse(R"([{"t_s": 1, "faults": 2}])"), "events[0].faults");
  expect_error(json::parse(R"([{"t_s": 1, "controler": "darc"}])"), "events[0].controler");
  expect_error(json::parse(R"([{"t_s": 1, "controller": "darc"}, {"t_s": 2, "estimator": "gradient"}])"),
               "events[1].estimator");  // DARC has no indirect estimator
  expect_error(json::parse(R"([{"t_s": 2, "payload_kg": 1}, {"t_s": 1, "payload_kg": 2}])"), "events[1].t_s");
  // Merging: the second event keeps the first one's k1 and changes k3 only.
  json f = e;
  f["events"] = json::parse(R"([{"t_s": 1, "gains": {"k1_1_s": [40, 30, 30]}}, {"t_s": 2, "gains": {"k3_1_s": [90, 90, 90]}}])");
  const auto x = run::experiment_from_json(f, "exp.json");
  ASSERT_EQ(x.events.size(), 2u);
  EXPECT_EQ(x.events[1].change.gains->k1_1_s[0], 40.0);
  EXPECT_EQ(x.events[1].change.gains->k3_1_s[0], 90.0);
  EXPECT_EQ(x.events[1].change.gains->k2_nm_s_rad, x.arc.k2_nm_s_rad);
  // Written back, an event holds whole values and reads back to the same experiment.
  const json again = json::parse(run::to_json(x).dump());
  EXPECT_EQ(again, json::parse(run::to_json(run::experiment_from_json(again, "again")).dump()));
}

}  // namespace
}  // namespace hydroarm
