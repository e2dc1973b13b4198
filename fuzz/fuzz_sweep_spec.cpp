// Fuzz target: bytes -> parse_json_text -> sweep::sweep_from_json (issue 14, the body of
// POST /api/sweeps), its members read by the experiment parser, and the round trip of what
// parses: to_json(s) must parse again to a spec with the same id and the same members.
//
// The work per input is capped as the server caps it: a spec of more than kMaxFuzzMembers
// members is parsed without reading its members (the server refuses over 10 000 before it reads
// any). Expected (not findings): FieldError and std::invalid_argument, the errors the spec and
// experiment readers document and Service::handle answers with 422. Anything else thrown, a
// sanitizer report, or a round trip that is refused or changes the sweep is a finding.

#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "fuzz/fuzz_check.hpp"
#include "model/json_fields.hpp"
#include "sweep/spec.hpp"

using namespace hydroarm;

namespace {
constexpr std::int64_t kMaxFuzzMembers = 1000;  // each member is one experiment parse (~50 us under ASan)
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  sweep::SweepSpec s;
  try {
    const nlohmann::json j = parse_json_text(text, "fuzz");
    s = sweep::sweep_from_json(j, "fuzz", "", false);  // no base_dir: a base path is refused, as on the server
    if (s.members > kMaxFuzzMembers) return 0;
    s = sweep::sweep_from_json(j, "fuzz", "", true);
  } catch (const FieldError&) {
    return 0;
  } catch (const std::invalid_argument&) {
    return 0;
  } catch (const std::exception& ex) {
    fuzz::unexpected("parse_json_text / sweep_from_json", ex);
  }
  std::string once, id;
  try {
    once = sweep::to_json(s).dump();
    id = sweep::sweep_id(s);
  } catch (const std::exception& ex) {
    fuzz::unexpected("to_json / sweep_id of an accepted spec", ex);
  }
  FUZZ_CHECK(id.size() == 16, "sweep_id is not 16 hex digits: " + id);
  sweep::SweepSpec again;
  try {
    again = sweep::sweep_from_json(parse_json_text(once, "fuzz (round trip)"), "fuzz (round trip)", "", false);
  } catch (const std::exception& ex) {
    fuzz::fail(std::string("the round trip of an accepted spec is refused: ") + ex.what() + "\n     to_json: " + once);
  }
  FUZZ_CHECK(sweep::sweep_id(again) == id, "the round trip changed the sweep's id\n     to_json: " + once);
  FUZZ_CHECK(again.members == s.members, "the round trip changed the members");
  // The members are a pure function of the spec and the index: the first and last agree.
  for (const std::int64_t i : {std::int64_t{0}, s.members - 1})
    FUZZ_CHECK(sweep::member_json(s, i).dump() == sweep::member_json(again, i).dump(),
               "member " + std::to_string(i) + " differs after the round trip");
  return 0;
}
