#include "server/http_server.hpp"

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <deque>
#include <map>
#include <optional>
#include <mutex>
#include <set>

#include <spdlog/spdlog.h>

namespace hydroarm::server {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using nlohmann::json;

namespace {

constexpr std::size_t kQueueFrames = 64;
constexpr auto kStallLimit = std::chrono::seconds(5);
constexpr int kSchema = 1;
// Telemetry kept for clients behind the live edge: 20 s at 1 kHz and real time (a 1 Hz client
// needs 1 s; at a target real-time factor of 20 it still needs 1 s of wall time).
constexpr std::uint64_t kBufferSamples = 20000;

class WsSession;

// The set of live WebSocket sessions (weak pointers; snapshot, then send outside the lock).
struct Hub {
  std::mutex m;
  std::vector<std::weak_ptr<WsSession>> sessions;
  void add(const std::shared_ptr<WsSession>& s) {
    std::lock_guard<std::mutex> l(m);
    sessions.push_back(s);
  }
  std::vector<std::shared_ptr<WsSession>> snapshot() {
    std::lock_guard<std::mutex> l(m);
    std::vector<std::shared_ptr<WsSession>> out;
    std::vector<std::weak_ptr<WsSession>> keep;
    for (auto& w : sessions)
      if (auto s = w.lock()) {
        out.push_back(s);
        keep.push_back(w);
      }
    sessions.swap(keep);
    return out;
  }
};

class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(tcp::socket&& socket, Service& service) : ws_(std::move(socket)), service_(service) {}

  template <class Body>
  void do_accept(http::request<Body> req) {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.async_accept(req, beast::bind_front_handler(&WsSession::on_accept, shared_from_this()));
  }

  // From the broadcaster (io thread): queue a frame; drop if the client is behind.
  void send(std::shared_ptr<const std::string> frame) {
    asio::post(ws_.get_executor(), [self = shared_from_this(), frame] { self->enqueue(frame); });
  }
  int every() const { return every_; }
  double rate_hz() const { return rate_hz_; }
  std::uint64_t dropped() const { return dropped_; }
  bool open() const { return open_; }
  // Stream bookkeeping of the broadcaster (io thread): the next sample seq to send, samples it
  // missed because it fell behind the buffer, the time of its last frame.
  std::optional<std::uint64_t> cursor;
  std::uint64_t skipped = 0;
  std::chrono::steady_clock::time_point last_frame{};

 private:
  void on_accept(beast::error_code ec) {
    if (ec) return;
    open_ = true;
    const RigStatus st = service_.rig().status();
    json hello = {{"type", "hello"},
                  {"schema_version", kSchema},
                  {"channels", {"telemetry", "run_status", "event"}},
                  {"telemetry_rate_hz", rate_hz_},
                  {"run", st.running ? json(st.run_id) : json(nullptr)},
                  {"columns", service_.rig().columns()}};
    enqueue(std::make_shared<const std::string>(hello.dump()));
    do_read();
  }
  void do_read() { ws_.async_read(buffer_, beast::bind_front_handler(&WsSession::on_read, shared_from_this())); }
  void on_read(beast::error_code ec, std::size_t) {
    if (ec) {
      open_ = false;
      return;
    }
    try {  // {"type": "subscribe", "rate_hz": R, "every": N}
      const json m = json::parse(beast::buffers_to_string(buffer_.data()));
      if (m.value("type", "") == "subscribe") {
        rate_hz_ = std::clamp(m.value("rate_hz", rate_hz_), 1.0, 200.0);
        every_ = std::clamp(m.value("every", every_), 1, 1000);
      }
    } catch (const std::exception&) {
    }
    buffer_.consume(buffer_.size());
    do_read();
  }
  void enqueue(std::shared_ptr<const std::string> frame) {
    if (!open_) return;
    if (queue_.size() >= kQueueFrames) {
      // Drop the oldest frame not being written: the front one's buffer belongs to the write
      // in flight (dropping it freed the buffer under async_write: found by bench/ws_load.py).
      queue_.erase(queue_.begin() + (writing_ ? 1 : 0));
      ++dropped_;
      if (full_since_ == std::chrono::steady_clock::time_point{}) full_since_ = std::chrono::steady_clock::now();
      if (std::chrono::steady_clock::now() - full_since_ > kStallLimit) {
        spdlog::warn("ws: client stalled for {} s; disconnecting", kStallLimit.count());
        open_ = false;
        beast::get_lowest_layer(ws_).close();
        return;
      }
    } else {
      full_since_ = {};
    }
    queue_.push_back(std::move(frame));
    if (!writing_) do_write();
  }
  void do_write() {
    writing_ = true;
    ws_.text(true);
    ws_.async_write(asio::buffer(*queue_.front()), beast::bind_front_handler(&WsSession::on_write, shared_from_this()));
  }
  void on_write(beast::error_code ec, std::size_t) {
    writing_ = false;
    if (ec) {
      open_ = false;
      return;
    }
    if (!queue_.empty()) queue_.pop_front();
    if (!queue_.empty()) do_write();
  }

  websocket::stream<beast::tcp_stream> ws_;
  Service& service_;
  beast::flat_buffer buffer_;
  std::deque<std::shared_ptr<const std::string>> queue_;
  bool writing_ = false, open_ = false;
  std::uint64_t dropped_ = 0;
  std::chrono::steady_clock::time_point full_since_{};
  double rate_hz_ = 50.0;
  int every_ = 1;
};

class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket&& socket, Service& service, Hub& hub)
      : stream_(std::move(socket)), service_(service), hub_(hub) {}
  void run() { do_read(); }

 private:
  void do_read() {
    parser_.emplace();
    parser_->body_limit(1024 * 1024);  // the service answers 413 beyond its own 64 KiB limit
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_, beast::bind_front_handler(&HttpSession::on_read, shared_from_this()));
  }
  void on_read(beast::error_code ec, std::size_t) {
    if (ec == http::error::end_of_stream) {
      stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
      return;
    }
    if (ec == http::error::body_limit) {
      HttpResponse r = problem(413, "", "the body is over the limit");
      return write(r, false, 11);
    }
    if (ec) return;
    auto req = parser_->release();
    if (websocket::is_upgrade(req)) {
      if (req.target() == "/ws") {
        auto ws = std::make_shared<WsSession>(stream_.release_socket(), service_);
        hub_.add(ws);
        ws->do_accept(std::move(req));
        spdlog::info("ws: client connected");
        return;
      }
    }
    HttpRequest in;
    in.method = std::string(req.method_string());
    in.target = std::string(req.target());
    in.body = req.body();
    for (const auto& f : req) {
      std::string name(f.name_string());
      std::transform(name.begin(), name.end(), name.begin(), [](unsigned char c) { return std::tolower(c); });
      in.headers[name] = std::string(f.value());
    }
    const auto t0 = std::chrono::steady_clock::now();
    HttpResponse out = service_.handle(in);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    spdlog::info("{} {} {} {:.1f} ms", in.method, in.target, out.status, ms);
    write(out, req.keep_alive(), req.version());
  }
  void write(const HttpResponse& r, bool keep_alive, unsigned version) {
    auto res = std::make_shared<http::response<http::string_body>>(static_cast<http::status>(r.status), version);
    res->set(http::field::server, std::string("hydroarm/") + kVersion);
    res->set(http::field::content_type, r.content_type);
    res->set(http::field::cache_control, "no-store");
    for (const auto& [k, v] : r.headers) res->set(k, v);
    res->body() = r.body;
    res->keep_alive(keep_alive);
    res->prepare_payload();
    http::async_write(stream_, *res, [self = shared_from_this(), res](beast::error_code ec, std::size_t) {
      if (ec) return;
      if (!res->keep_alive()) {
        self->stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
        return;
      }
      self->do_read();
    });
  }

  beast::tcp_stream stream_;
  Service& service_;
  Hub& hub_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

}  // namespace

struct HttpServer::Impl {
  Service& service;
  asio::io_context ioc{1};
  tcp::acceptor acceptor{ioc};
  asio::steady_timer tick{ioc};
  asio::signal_set signals{ioc, SIGINT, SIGTERM};
  Hub hub;
  std::int64_t last_run = -1;
  std::string last_status;
  // Telemetry not yet sent to every client: sample seq buffer_first + k is buffer[k]. Each client
  // has its own cursor, so a client at any rate gets every sample since its previous frame.
  std::deque<TelemetrySample> buffer;
  std::uint64_t buffer_first = 0;

  explicit Impl(Service& s) : service(s) {}

  void accept() {
    acceptor.async_accept(asio::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
      if (!ec) std::make_shared<HttpSession>(std::move(socket), service, hub)->run();
      if (acceptor.is_open()) accept();
    });
  }

  // 200 Hz tick: gather the rig's samples; each client gets a frame when its period is due.
  void on_tick() {
    auto fresh = service.rig().telemetry().drain();
    buffer.insert(buffer.end(), std::make_move_iterator(fresh.begin()), std::make_move_iterator(fresh.end()));
    const RigStatus st = service.rig().status();
    const auto sessions = hub.snapshot();
    const auto now = std::chrono::steady_clock::now();
    if (st.run_id != last_run || st.status != last_status) {
      last_run = st.run_id;
      last_status = st.status;
      json msg = {{"type", "run_status"}, {"run_id", st.run_id ? json(st.run_id) : json(nullptr)}, {"status", st.status},
                  {"columns", service.rig().columns()}};
      auto frame = std::make_shared<const std::string>(msg.dump());
      for (auto& s : sessions) s->send(frame);
    }
    for (auto& ev : service.rig().drain_events()) {
      ev["type"] = "event";
      auto frame = std::make_shared<const std::string>(ev.dump());
      for (auto& s : sessions) s->send(frame);
    }
    const std::uint64_t end = buffer_first + buffer.size();
    // The samples array of one (cursor, decimation) is encoded once per tick for all its clients.
    std::map<std::pair<std::uint64_t, int>, std::shared_ptr<const std::string>> encoded;
    for (auto& s : sessions) {
      if (!s->open()) continue;
      if (!s->cursor) s->cursor = end;  // a new client starts at the live edge
      const auto period = std::chrono::duration<double>(1.0 / s->rate_hz());
      if (now - s->last_frame < period) continue;
      s->last_frame = now;
      if (*s->cursor < buffer_first) {  // older than the buffer keeps (kBufferSamples)
        s->skipped += buffer_first - *s->cursor;
        s->cursor = buffer_first;
      }
      const std::uint64_t from = *s->cursor;
      const auto every = static_cast<std::uint64_t>(s->every());
      std::uint64_t first = from + (every - from % every) % every;  // decimation by stream seq
      if (first >= end) continue;
      // One run per frame (its columns): stop at the first sample of a later run.
      const std::int64_t run = buffer[first - buffer_first].run_id;
      std::uint64_t stop = first;
      while (stop < end && buffer[stop - buffer_first].run_id == run) ++stop;
      s->cursor = stop;
      const std::uint64_t newest = first + (stop - 1 - first) / every * every;  // the frame's last sample
      auto& samples = encoded[{from, s->every()}];
      if (!samples) {
        json rows = json::array();
        for (std::uint64_t k = first; k < stop; k += every) rows.push_back(buffer[k - buffer_first].values);
        samples = std::make_shared<const std::string>(rows.dump());
      }
      const TelemetrySample& last = buffer[newest - buffer_first];
      json head = {{"type", "telemetry"}, {"run_id", last.run_id}, {"every", s->every()},
                   {"newest_sample_wall_s", last.wall_s},
                   {"dropped", s->dropped()}, {"skipped_samples", s->skipped}, {"rig_dropped", st.telemetry_dropped},
                   {"realtime_factor", st.realtime_factor}, {"jitter_p99_us", st.jitter_p99_us}};
      std::string frame = head.dump();
      frame.pop_back();  // '}': the shared samples array goes in as the last member
      frame += ",\"samples\":";
      frame += *samples;
      frame += '}';
      s->send(std::make_shared<const std::string>(std::move(frame)));
    }
    // Keep what a client has not been sent yet, at most kBufferSamples.
    std::uint64_t keep_from = end;
    for (auto& s : sessions)
      if (s->open() && s->cursor) keep_from = std::min(keep_from, *s->cursor);
    if (end - keep_from > kBufferSamples) keep_from = end - kBufferSamples;
    while (buffer_first < keep_from) {
      buffer.pop_front();
      ++buffer_first;
    }
    tick.expires_after(std::chrono::milliseconds(5));
    tick.async_wait([this](beast::error_code ec) {
      if (!ec) on_tick();
    });
  }
};

HttpServer::HttpServer(Service& service, const std::string& host, unsigned short port)
    : impl_(std::make_unique<Impl>(service)) {
  const tcp::endpoint ep(asio::ip::make_address(host), port);
  impl_->acceptor.open(ep.protocol());
  impl_->acceptor.set_option(asio::socket_base::reuse_address(true));
  impl_->acceptor.bind(ep);
  impl_->acceptor.listen(asio::socket_base::max_listen_connections);
}

HttpServer::~HttpServer() = default;

unsigned short HttpServer::port() const { return impl_->acceptor.local_endpoint().port(); }

void HttpServer::run(bool handle_signals) {
  if (handle_signals)
    impl_->signals.async_wait([this](beast::error_code ec, int sig) {
      if (!ec) spdlog::info("signal {}: shutting down", sig);
      stop();
    });
  impl_->accept();
  impl_->on_tick();
  impl_->ioc.run();
}

void HttpServer::stop() {
  asio::post(impl_->ioc, [this] {
    beast::error_code ec;
    impl_->acceptor.close(ec);
    impl_->tick.cancel();
    impl_->signals.cancel();
    impl_->ioc.stop();
  });
}

}  // namespace hydroarm::server
