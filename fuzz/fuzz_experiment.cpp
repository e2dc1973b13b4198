// Fuzz target: bytes -> sim::parse_json_text -> run::experiment_from_json, and the round
// trip of what parses: to_json(e) must parse again to an experiment whose JSON is the same.
//
// Expected (not findings): FieldError (bad JSON, bad field) and std::invalid_argument, the two
// errors the experiment readers document and Service::handle answers with 422. Anything else
// thrown, a sanitizer report, or a round trip that fails or changes the experiment is a finding.

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "run/experiment.hpp"
#include "fuzz/fuzz_check.hpp"
#include "model/json_fields.hpp"

using namespace hydroarm;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  run::Experiment e;
  try {
    const nlohmann::json j = parse_json_text(text, "fuzz");
    e = run::experiment_from_json(j, "fuzz");
  } catch (const FieldError&) {
    return 0;
  } catch (const std::invalid_argument&) {
    return 0;
  } catch (const std::exception& ex) {
    fuzz::unexpected("parse_json_text / experiment_from_json", ex);
  }
  // Round trip: what was accepted once is accepted again, unchanged.
  std::string once, twice;
  try {
    once = run::to_json(e).dump();
  } catch (const std::exception& ex) {
    fuzz::unexpected("to_json of an accepted experiment", ex);
  }
  try {
    const nlohmann::json j2 = parse_json_text(once, "fuzz (round trip)");
    twice = run::to_json(run::experiment_from_json(j2, "fuzz (round trip)")).dump();
  } catch (const std::exception& ex) {
    fuzz::fail(std::string("the round trip of an accepted experiment is refused: ") + ex.what() +
               "\n     to_json: " + once);
  }
  FUZZ_CHECK(once == twice, "to_json changed in the round trip\n     first:  " + once + "\n     second: " + twice);
  return 0;
}
