// health_trends (GET /api/trends) as the dashboard reads it: each indicator once with its human
// label and unit, the plant's truth beside the estimate where the summary knows it, how many
// baseline runs there are so far, and the runs whose experiment settings changed.
#include <gtest/gtest.h>

#include "server/trends.hpp"

namespace hydroarm {
namespace {

using nlohmann::json;

db::RunRecord run(std::int64_t id, json summary, json config) {
  db::RunRecord r;
  r.id = id;
  r.status = "completed";
  r.name = "swing";
  r.summary = std::move(summary);
  r.config = std::move(config);
  return r;
}

const json* indicator(const json& t, const std::string& name) {
  for (const auto& i : t["indicators"])
    if (i["indicator"] == name) return &i;
  return nullptr;
}

TEST(Trends, EachIndicatorOnceWithLabelUnitAndTruthEvenWhenARunLacksIt) {
  const json cfg = {{"payload_kg", 22.5}, {"seed", 1}};
  std::vector<db::RunRecord> runs;
  // Run 1 did not converge: no payload_convergence_s. The indicator must still be listed once.
  runs.push_back(run(1, {{"payload_estimate_kg", 22.4}, {"payload_true_kg", 22.5}, {"payload_convergence_s", nullptr},
                         {"friction_estimate_n_s_m", {700, 0, 0}}, {"friction_true_n_s_m", {750, 800, 800}}}, cfg));
  runs.push_back(run(2, {{"payload_estimate_kg", 22.6}, {"payload_true_kg", 22.5}, {"payload_convergence_s", 10.0}}, cfg));
  json cfg3 = cfg;
  cfg3["payload_kg"] = 11.0;
  cfg3["seed"] = 3;  // a new seed alone is no change of experiment
  runs.push_back(run(3, {{"payload_estimate_kg", 11.1}, {"payload_true_kg", 11.0}, {"payload_convergence_s", 9.0}}, cfg3));
  const json t = server::health_trends(runs, server::TrendOptions{});

  std::map<std::string, int> seen;
  for (const auto& i : t["indicators"]) ++seen[i["indicator"].get<std::string>()];
  for (const auto& [name, n] : seen) EXPECT_EQ(n, 1) << name;

  const json* conv = indicator(t, "payload_convergence_s");
  ASSERT_NE(conv, nullptr);
  EXPECT_EQ((*conv)["label"], "payload convergence time");
  EXPECT_EQ((*conv)["unit"], "s");
  EXPECT_EQ((*conv)["runs"], json({2, 3}));
  EXPECT_EQ((*conv)["status"], "insufficient_baseline");
  EXPECT_EQ((*conv)["baseline"]["have"], 2);
  EXPECT_EQ((*conv)["baseline"]["runs"], 5);
  EXPECT_FALSE(conv->contains("truth"));

  const json* payload = indicator(t, "payload_estimate_kg");
  ASSERT_NE(payload, nullptr);
  EXPECT_EQ((*payload)["truth"], json({22.5, 22.5, 11.0}));
  const json* friction = indicator(t, "friction_estimate_n_s_m_1");
  ASSERT_NE(friction, nullptr);
  EXPECT_EQ((*friction)["label"], "viscous friction estimate, joint 1 (swing)");
  EXPECT_EQ((*friction)["unit"], "N·s/m");
  EXPECT_EQ((*friction)["truth"], json({750}));

  EXPECT_EQ(t["runs"]["1"]["config_changes"], json::array());
  EXPECT_EQ(t["runs"]["2"]["config_changes"], json::array());
  EXPECT_EQ(t["runs"]["3"]["config_changes"], json({"payload_kg"}));
}

}  // namespace
}  // namespace hydroarm
