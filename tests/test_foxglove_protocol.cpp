// The Foxglove WebSocket protocol without sockets (server/foxglove_protocol.hpp): subprotocol
// choice, client messages parsed or refused with a message naming the field, server messages and
// little-endian frames byte for byte, subscriptions and parameter watches bounded, settings as
// parameters and back as a PATCH body, the run services as REST calls.
#include <gtest/gtest.h>

#include "server/foxglove_protocol.hpp"

using namespace hydroarm::server;
using namespace hydroarm::server::foxglove;
using nlohmann::json;

namespace {

// The error text a message gets (the test fails if it parses).
std::string error_of(std::string_view text, bool binary = false) {
  try {
    binary ? parse_binary(text) : parse_text(text);
  } catch (const ProtocolError& e) {
    return e.what();
  }
  ADD_FAILURE() << "parsed: " << text;
  return {};
}

std::string bytes(std::initializer_list<int> b) {
  std::string s;
  for (int c : b) s.push_back(static_cast<char>(c));
  return s;
}

}  // namespace

TEST(FoxgloveProtocol, PicksTheFirstSupportedSubprotocolOfTheClientsList) {
  EXPECT_EQ(pick_subprotocol("foxglove.websocket.v1"), "foxglove.websocket.v1");
  EXPECT_EQ(pick_subprotocol("chat, foxglove.sdk.v1 ,foxglove.websocket.v1"), "foxglove.sdk.v1");
  EXPECT_EQ(pick_subprotocol(""), std::nullopt);
  EXPECT_EQ(pick_subprotocol("foxglove.websocket.v2, ros"), std::nullopt);
  EXPECT_EQ(pick_subprotocol("xfoxglove.websocket.v1"), std::nullopt);
}

TEST(FoxgloveProtocol, ParsesEveryClientOp) {
  const auto sub = std::get<Subscribe>(parse_text(R"({"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":7,"channelId":1}]})"));
  ASSERT_EQ(sub.subscriptions.size(), 2u);
  EXPECT_EQ(sub.subscriptions[1].id, 7u);
  EXPECT_EQ(sub.subscriptions[1].channel_id, 1u);
  EXPECT_EQ(std::get<Unsubscribe>(parse_text(R"({"op":"unsubscribe","subscriptionIds":[4294967295]})")).subscription_ids[0],
            4294967295u);
  const auto get = std::get<GetParameters>(parse_text(R"({"op":"getParameters","parameterNames":["payload_kg"],"id":"r1"})"));
  EXPECT_EQ(get.names, std::vector<std::string>{"payload_kg"});
  EXPECT_EQ(get.id, "r1");
  const auto set = std::get<SetParameters>(
      parse_text(R"({"op":"setParameters","parameters":[{"name":"payload_kg","value":10,"type":"float64"}]})"));
  EXPECT_EQ(set.parameters[0].value, 10);
  EXPECT_FALSE(set.id);
  EXPECT_EQ(std::get<SubscribeParameterUpdates>(parse_text(R"({"op":"subscribeParameterUpdates","parameterNames":["a"]})")).names.size(), 1u);
  EXPECT_TRUE(std::holds_alternative<UnsubscribeParameterUpdates>(
      parse_text(R"({"op":"unsubscribeParameterUpdates","parameterNames":[]})")));
  // A service call request: 0x02 | u32 service | u32 call | u32 encoding length | encoding | data.
  const auto call = std::get<ServiceCall>(parse_binary(bytes({2, 1, 0, 0, 0, 0x2a, 0, 0, 0, 4, 0, 0, 0}) + "json{}"));
  EXPECT_EQ(call.service_id, 1u);
  EXPECT_EQ(call.call_id, 42u);
  EXPECT_EQ(call.encoding, "json");
  EXPECT_EQ(call.data, "{}");
}

TEST(FoxgloveProtocol, RefusesBadMessagesNamingTheFieldAndTheRange) {
  EXPECT_NE(error_of("{").find("message"), std::string::npos);
  EXPECT_NE(error_of("[]").find("'op'"), std::string::npos);
  EXPECT_NE(error_of(R"({"op":"dance"})").find("\"dance\" is not known"), std::string::npos);
  EXPECT_NE(error_of(R"({"op":"advertise","channels":[]})").find("not supported"), std::string::npos);
  EXPECT_NE(error_of(R"({"op":"subscribe"})").find("'subscriptions' is missing"), std::string::npos);
  const std::string big = error_of(R"({"op":"subscribe","subscriptions":[{"id":1e20,"channelId":1}]})");
  EXPECT_NE(big.find("subscriptions[0].id"), std::string::npos) << big;
  EXPECT_NE(big.find("[0, 4294967295]"), std::string::npos) << big;
  EXPECT_NE(error_of(R"({"op":"unsubscribe","subscriptionIds":[-1]})").find("subscriptionIds[0]"), std::string::npos);
  EXPECT_NE(error_of(R"({"op":"getParameters","parameterNames":[1]})").find("parameterNames[0]"), std::string::npos);
  EXPECT_NE(error_of(R"({"op":"setParameters","parameters":[{"name":"x","value":"a","type":"float64"}]})").find(".type"),
            std::string::npos);
  EXPECT_NE(error_of(R"({"op":"getParameters","parameterNames":[],"id":5})").find("'id'"), std::string::npos);
  std::string many = R"({"op":"getParameters","parameterNames":[)";
  for (std::size_t i = 0; i <= kMaxNamesPerMessage; ++i) many += std::string(i ? "," : "") + "\"a\"";
  EXPECT_NE(error_of(many + "]}").find("at most 256"), std::string::npos);
  EXPECT_NE(error_of("", true).find("empty"), std::string::npos);
  EXPECT_NE(error_of(bytes({1, 0, 0, 0, 0}), true).find("clientPublish"), std::string::npos);
  EXPECT_NE(error_of(bytes({9}), true).find("opcode 9"), std::string::npos);
  EXPECT_NE(error_of(bytes({2, 1, 0}), true).find("at least 13"), std::string::npos);
  EXPECT_NE(error_of(bytes({2, 1, 0, 0, 0, 1, 0, 0, 0, 0xff, 0xff, 0xff, 0xff}), true).find("exceeds"), std::string::npos);
}

TEST(FoxgloveProtocol, BuildsServerMessagesAndLittleEndianFrames) {
  const json info = json::parse(server_info("s1"));
  EXPECT_EQ(info["op"], "serverInfo");
  EXPECT_EQ(info["capabilities"], json({"parameters", "parametersSubscribe", "services", "time"}));
  EXPECT_EQ(info["supportedEncodings"], json({"json"}));
  EXPECT_EQ(info["sessionId"], "s1");
  const json adv = json::parse(advertise({{5, hydroarm::interop::event_channel()}}));
  EXPECT_EQ(adv["channels"][0]["id"], 5);
  EXPECT_EQ(adv["channels"][0]["topic"], "/hydroarm/events");
  EXPECT_EQ(adv["channels"][0]["encoding"], "json");
  EXPECT_EQ(adv["channels"][0]["schemaEncoding"], "jsonschema");
  EXPECT_TRUE(json::parse(adv["channels"][0]["schema"].get<std::string>()).is_object());
  EXPECT_EQ(json::parse(status(StatusLevel::error, "bad"))["level"], 2);
  EXPECT_EQ(json::parse(parameter_values({{"payload_kg", 3.5}}, "r"))["id"], "r");
  EXPECT_FALSE(json::parse(parameter_values({}, std::nullopt)).contains("id"));
  EXPECT_EQ(json::parse(service_call_failure(2, 9, "no"))["callId"], 9);
  EXPECT_EQ(message_data_header(0x01020304, 0x1122334455667788ull),
            bytes({1, 4, 3, 2, 1, 0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11}));
  EXPECT_EQ(message_data_header(1, 2).size(), kMessageDataHeaderBytes);
  EXPECT_EQ(time_frame(1'000'000'000ull), bytes({2, 0x00, 0xca, 0x9a, 0x3b, 0, 0, 0, 0}));
  EXPECT_EQ(service_call_response(1, 2, "json", "{}"), bytes({3, 1, 0, 0, 0, 2, 0, 0, 0, 4, 0, 0, 0}) + "json{}");
  const json svc = json::parse(advertise_services());
  ASSERT_EQ(svc["services"].size(), 2u);
  EXPECT_EQ(svc["services"][0]["name"], "start_run");
  EXPECT_EQ(svc["services"][1]["request"]["schemaEncoding"], "jsonschema");
  EXPECT_TRUE(json::parse(svc["services"][1]["response"]["schema"].get<std::string>()).is_object());
}

TEST(FoxgloveProtocol, SubscriptionsApplyWholeOrNotAtAllAndAreBounded) {
  Subscriptions s;
  const std::set<std::uint32_t> channels = {1, 2, 3};
  s.apply(Subscribe{{{0, 1}, {1, 3}}}, channels);
  EXPECT_EQ(s.by_id().size(), 2u);
  EXPECT_THROW(s.apply(Subscribe{{{2, 2}, {3, 9}}}, channels), ProtocolError);  // 9 not advertised
  EXPECT_THROW(s.apply(Subscribe{{{0, 2}}}, channels), ProtocolError);          // id 0 in use
  EXPECT_THROW(s.apply(Subscribe{{{5, 2}, {5, 1}}}, channels), ProtocolError);  // twice in one message
  EXPECT_EQ(s.by_id().size(), 2u);
  EXPECT_THROW(s.apply(Unsubscribe{{1, 77}}), ProtocolError);
  EXPECT_EQ(s.by_id().size(), 2u);
  s.apply(Unsubscribe{{1}});
  EXPECT_EQ(s.by_id().size(), 1u);
  Subscribe many;
  for (std::uint32_t i = 100; i < 100 + kMaxSubscriptions; ++i) many.subscriptions.push_back({i, 2});
  EXPECT_THROW(s.apply(many, channels), ProtocolError);  // one over the bound with the one held
  s.retain({2, 3});
  EXPECT_TRUE(s.empty());  // channel 1 went
}

TEST(FoxgloveProtocol, SettingsAreParametersByPathAndSetParametersIsAMergePatch) {
  const json settings = {{"payload_kg", 22.5}, {"gains", {{"k1_1_s", {30, 50, 50}}, {"robust", true}}},
                         {"plant_overrides", json::object()}, {"trajectory", {{"joints", json::array({json{{"move", true}}})}}}};
  const std::vector<Parameter> all = parameters_of(settings);
  std::vector<std::string> names;
  for (const auto& p : all) names.push_back(p.name);
  EXPECT_EQ(names, (std::vector<std::string>{"gains.k1_1_s", "gains.robust", "payload_kg", "plant_overrides", "trajectory.joints"}));
  EXPECT_EQ(select(all, {"payload_kg", "nope"}).size(), 1u);
  EXPECT_EQ(select(all, {}).size(), all.size());
  EXPECT_EQ(patch_of({{"payload_kg", 10}, {"gains.robust", false}}), json({{"payload_kg", 10}, {"gains", {{"robust", false}}}}));
  EXPECT_THROW(patch_of({{"gains", json::object()}, {"gains.robust", false}}), ProtocolError);
  EXPECT_THROW(patch_of({{"payload_kg", 1}, {"payload_kg", 2}}), ProtocolError);
  EXPECT_THROW(patch_of({{"gains..robust", 1}}), ProtocolError);
  EXPECT_THROW(patch_of({{"payload_kg", json(json::value_t::discarded)}}), ProtocolError);
  HttpResponse rig{200, "application/json", json({{"settings", settings}}).dump(), {}, {}};
  EXPECT_EQ(parameters_of_rig(rig).size(), all.size());
  rig.status = 503;
  EXPECT_TRUE(parameters_of_rig(rig).empty());
}

TEST(FoxgloveProtocol, ParameterWatchReportsOnlyChangesOfWatchedNames) {
  ParameterWatch w;
  w.subscribe({"payload_kg"});
  EXPECT_TRUE(w.changes({{"payload_kg", 1}, {"seed", 1}}).empty());  // first look: recorded
  EXPECT_TRUE(w.changes({{"payload_kg", 1}, {"seed", 2}}).empty());
  const auto c = w.changes({{"payload_kg", 2}});
  ASSERT_EQ(c.size(), 1u);
  EXPECT_EQ(c[0].value, 2);
  // What a subscriber gets at once is its starting point: the next change is a change.
  EXPECT_EQ(w.record({{"payload_kg", 5}, {"seed", 1}}, {"payload_kg", "seed"}).size(), 1u);  // seed: not watched
  EXPECT_EQ(w.changes({{"payload_kg", 6}}).size(), 1u);
  w.unsubscribe({"payload_kg"});
  EXPECT_TRUE(w.empty());
  std::vector<std::string> many;
  for (std::size_t i = 0; i <= kMaxParameterSubscriptions; ++i) many.push_back(std::string("p").append(std::to_string(i)));  // not "p" + ...: GCC 12's false -Wrestrict
  EXPECT_THROW(w.subscribe(many), ProtocolError);
  EXPECT_TRUE(w.empty());
}

TEST(FoxgloveProtocol, ServicesAreTheRunApiWithTheUpgradesHeaders) {
  auto call = [](std::uint32_t id, std::string data, std::string enc = "json") { return ServiceCall{id, 1, enc, data}; };
  const RestCall start = rest_call(call(kServiceStartRun, ""), std::nullopt);
  EXPECT_EQ(start.method + " " + start.target + " " + start.body, "POST /api/runs ");
  EXPECT_EQ(rest_call(call(kServiceStartRun, R"({"experiment":{"duration_s":5}})"), std::nullopt).body, R"({"duration_s":5})");
  EXPECT_EQ(rest_call(call(kServiceStopRun, "{}"), 7).target, "/api/runs/7/stop");
  EXPECT_EQ(rest_call(call(kServiceStopRun, R"({"run_id":3})"), 7).target, "/api/runs/3/stop");
  EXPECT_THROW(rest_call(call(kServiceStopRun, "{}"), std::nullopt), ProtocolError);  // nothing runs
  EXPECT_THROW(rest_call(call(kServiceStopRun, R"({"run_id":0})"), 7), ProtocolError);
  EXPECT_THROW(rest_call(call(kServiceStartRun, R"({"x":1})"), std::nullopt), ProtocolError);
  EXPECT_THROW(rest_call(call(kServiceStartRun, "{}", "cbor"), std::nullopt), ProtocolError);
  EXPECT_THROW(rest_call(call(kServiceStartRun, "[1]"), std::nullopt), ProtocolError);
  EXPECT_THROW(rest_call(call(99, "{}"), std::nullopt), ProtocolError);
  const HttpRequest r = rest_request({"PATCH", "/api/rig", "{}"}, {{"authorization", "Bearer t"}, {"origin", "o"},
                                                                  {"host", "h"}, {"cookie", "c"}});
  EXPECT_EQ(r.headers.size(), 4u);  // host, origin, authorization, content-type; no cookie
  EXPECT_EQ(r.headers.at("content-type"), "application/json");
  const std::string m = failure_message({422, "application/problem+json", R"({"detail":"payload_kg = 99 must be in [0, 50]"})", {}, {}});
  EXPECT_EQ(m, "refused (HTTP 422): payload_kg = 99 must be in [0, 50]");
  EXPECT_NE(failure_message({401, "", "{}", {}, {}}).find("upgrade request"), std::string::npos);
}
