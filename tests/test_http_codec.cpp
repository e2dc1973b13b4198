// The transport's framing (server/http_codec.hpp: the server's own Beast parser and limits) and
// the WebSocket client messages (server/ws_protocol.hpp), from raw bytes, without sockets.

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "server/http_codec.hpp"
#include "server/ws_protocol.hpp"

namespace hydroarm {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

class CodecTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = fs::path(::testing::TempDir()) / ("hydroarm_codec_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir);
    fs::create_directories(dir);
    cfg.db_path = (dir / "test.db").string();
    cfg.web_root = std::string(HYDROARM_SOURCE_DIR) + "/web";
    cfg.experiment_path = std::string(HYDROARM_SOURCE_DIR) + "/experiments/swing_diarc_ls.json";
    service = std::make_unique<server::Service>(cfg);
  }
  void TearDown() override {
    service.reset();
    fs::remove_all(dir);
  }
  std::string serve(const std::string& bytes) { return server::serve_bytes(*service, bytes); }
  static int status_of(const std::string& response) {
    return response.rfind("HTTP/1.1 ", 0) == 0 ? std::stoi(response.substr(9, 3)) : -1;
  }
  fs::path dir;
  server::ServiceConfig cfg;
  std::unique_ptr<server::Service> service;
};

TEST_F(CodecTest, FramingErrorsAreAnsweredBeforeTheClose) {
  const std::string target16k = "/api/health?" + std::string(16000, 'a');
  std::string fields9k;
  for (int i = 0; i < 90; ++i) fields9k += "X-" + std::to_string(i) + ": " + std::string(100, 'a') + "\r\n";
  struct Case {
    std::string bytes;
    int status;
  };
  const std::vector<Case> cases{
      {"GET /api/health HTTP/1.1\r\nHost: x\r\nContent-Length: abc\r\n\r\n", 400},
      {"GET " + target16k + " HTTP/1.1\r\nHost: x\r\n\r\n", 414},
      {"GET /api/health?" + std::string(40000, 'a') + " HTTP/1.1\r\nHost: x\r\n\r\n", 414},
      {"GET /api/health?" + std::string(70000, 'a') + " HTTP/1.1\r\nHost: x\r\n\r\n", 414},  // over the parser's limit
      {"GET /api/health HTTP/1.1\r\nHost: x\r\n" + fields9k + "\r\n", 431},
      {"GET /api/health HTTP/1.1\r\nHost: x\r\n" + fields9k + fields9k + fields9k + "\r\n", 431},
      {"POST /api/runs HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip\r\n\r\nabc", 501},
      {"POST /api/runs HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: gzip, chunked\r\n\r\n0\r\n\r\n", 501},
      {"GET /api/health HTTP/1.1\r\nHost: x\r\nX-A: " + std::string(65536, 'a') + "\r\n\r\n", 431},
      {"PATCH /api/rig HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 100000\r\n\r\n{", 413},
      {"GET /api/health HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\n", 400},
      {"GET\x01 / HTTP/1.1\r\n\r\n", 400},
      {"GET /api/health HTTP/1.1\r\nHost: 127.0.0.1\r\nHost: evil.example\r\n\r\n", 400},
      {"GET /api/health HTTP/1.1\r\n\r\n", 400},
  };
  for (const auto& c : cases) {
    const std::string out = serve(c.bytes);
    EXPECT_EQ(status_of(out), c.status) << c.bytes.substr(0, 80) << "\n-> " << out.substr(0, 200);
    EXPECT_NE(out.find("Connection: close"), std::string::npos) << c.status;
    EXPECT_NE(out.find("application/problem+json"), std::string::npos) << c.status;
  }
}

TEST_F(CodecTest, TheCriticalRequestsOfIssue9AreAnswered) {
  for (const std::string target : {"/api/runs/%ff", "/%ff", "/api/runs?status=%ff", "/api/runs/%-1", "?x", "//etc/passwd"}) {
    const std::string out = serve("GET " + target + " HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
    const int st = status_of(out);
    EXPECT_TRUE(st >= 400 && st < 500) << target << " -> " << out.substr(0, 200);
    EXPECT_TRUE(json::accept(out.substr(out.find("\r\n\r\n") + 4))) << target;
  }
  EXPECT_EQ(status_of(serve("GET /api/health HTTP/1.1\r\nHost: x\r\n\r\n")), 200);
}

TEST_F(CodecTest, HeadCarriesTheLengthButNoBodyAndPipelinedRequestsAreAnsweredInOrder) {
  const std::string out = serve(
      "HEAD /api/health HTTP/1.1\r\nHost: x\r\n\r\n"
      "GET /api/health HTTP/1.1\r\nHost: x\r\n\r\n"
      "GET /nope HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n");
  const auto get_at = out.find("HTTP/1.1 200", 1);
  ASSERT_NE(get_at, std::string::npos) << out;
  const std::string head = out.substr(0, get_at);
  EXPECT_EQ(status_of(head), 200);
  EXPECT_EQ(head.substr(head.size() - 4), "\r\n\r\n");  // the header only
  const auto len_at = head.find("Content-Length: ");
  ASSERT_NE(len_at, std::string::npos);
  const int head_len = std::stoi(head.substr(len_at + 16));
  const std::string get = out.substr(get_at, out.find("HTTP/1.1 404") - get_at);
  EXPECT_EQ(static_cast<int>(get.size() - get.find("\r\n\r\n") - 4), head_len);  // GET's body, HEAD's length
  EXPECT_NE(out.find("HTTP/1.1 404"), std::string::npos);
}

// Found by fuzz_http: HTTP/1.0 got an HTTP/1.0 status line (the server speaks 1.1, RFC 9110 6.2).
TEST_F(CodecTest, AnHttp10RequestGetsAnHttp11AnswerAndTheClose) {
  const std::string out = serve("GET /api/health HTTP/1.0\r\n\r\nGET /api/health HTTP/1.0\r\n\r\n");
  EXPECT_EQ(out.rfind("HTTP/1.1 200", 0), 0u) << out;
  EXPECT_NE(out.find("Connection: close"), std::string::npos);
  EXPECT_EQ(out.find("HTTP/1.1", 1), std::string::npos);  // nothing after the close
}

// Found by fuzz_http: a download over 64 KiB joined into one string never ended (each call
// measured the part by the whole string). Every row arrives, through serve_bytes as a client.
TEST_F(CodecTest, ASampleDownloadOverManyPartsArrivesWhole) {
  auto e = nlohmann::json::parse(std::ifstream(cfg.experiment_path));
  e["duration_s"] = 5.0;  // 5001 rows of ~700 bytes: ~3.5 MB, ~50 parts
  const std::string body = nlohmann::json{{"experiment", e}}.dump();
  const std::string post = "POST /api/experiments HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: " +
                           std::to_string(body.size()) + "\r\n\r\n" + body;
  ASSERT_EQ(status_of(serve(post)), 202);
  service->wait_batches();
  service->flush_store();
  const std::string out = serve("GET /api/runs/1/samples?format=csv HTTP/1.1\r\nHost: x\r\n\r\n");
  ASSERT_EQ(status_of(out), 200) << out.substr(0, 300);
  const std::string csv = out.substr(out.find("\r\n\r\n") + 4);
  EXPECT_GT(csv.size(), 10u * 64 * 1024);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 1 + 5001);
}

TEST_F(CodecTest, RepeatedHeadersAreJoinedSoTwoTokensNeverPass) {
  service.reset();
  cfg.api_token = "t0ken";
  service = std::make_unique<server::Service>(cfg);
  const std::string patch = "PATCH /api/rig HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 18\r\n";
  EXPECT_EQ(status_of(serve(patch + "authorization: bearer t0ken\r\n\r\n{\"payload_kg\": 10}")), 200);
  EXPECT_EQ(status_of(serve(patch + "Authorization: Bearer wrong\r\nAuthorization: Bearer t0ken\r\n\r\n{\"payload_kg\": 10}")), 401);
  EXPECT_EQ(status_of(serve(patch + "Authorization: Bearer t0ken\r\nAuthorization: Bearer wrong\r\n\r\n{\"payload_kg\": 10}")), 401);
}

TEST(WsProtocol, HandshakeKeyIsSixteenBytesInBase64) {
  EXPECT_TRUE(server::codec::valid_websocket_key("dGhlIHNhbXBsZSBub25jZQ=="));  // RFC 6455's example
  for (const char* bad : {"", "dGhlIHNhbXBsZSBub25jZQ", "dGhlIHNhbXBsZSBub25jZQ=", "dGhlIHNhbXBsZSBub25jZ===",
                          "dGhlIHNhbXBsZSBub25j\xff==", "dGhlIHNhbXBsZSBub25jZQ==x"})
    EXPECT_FALSE(server::codec::valid_websocket_key(bad)) << bad;
}

TEST(WsProtocol, SubscribeValidatesEveryFieldAndChangesNothingOnError) {
  server::WsClientSettings s;
  EXPECT_EQ(server::apply_client_message(R"({"type": "subscribe", "rate_hz": 10, "every": 5})", s), std::nullopt);
  EXPECT_EQ(s.rate_hz, 10.0);
  EXPECT_EQ(s.every, 5);
  // every = 1e20 was a float-to-int overflow (UBSan) clamped into range; now an error naming it.
  for (const char* bad : {R"({"type":"subscribe","every":1e20})", R"({"type":"subscribe","rate_hz":-1e308})",
                          R"({"type":"subscribe","every":"5"})", R"({"type":"subscribe","every":2.5})",
                          R"({"type":"subscribe","rate_hz":0.5,"every":2})", R"({"type":"subscribe","rate_hz":201})",
                          R"({"type":"subscribe","colour":1})", R"({"type":"unsubscribe"})", R"({"type":5})", "[]",
                          "null", "\xff", "{", "", R"({"type":"subscribe","every":null})"}) {
    const auto err = server::apply_client_message(bad, s);
    EXPECT_TRUE(err.has_value()) << bad;
    EXPECT_EQ(s.rate_hz, 10.0) << bad;
    EXPECT_EQ(s.every, 5) << bad;
  }
  EXPECT_NE(server::apply_client_message(R"({"type":"subscribe","every":1e20})", s)->find("every"), std::string::npos);
  EXPECT_NE(server::apply_client_message(std::string(5000, '[') + std::string(5000, ']'), s), std::nullopt);
}

}  // namespace
}  // namespace hydroarm
