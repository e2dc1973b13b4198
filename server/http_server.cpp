#include "server/http_server.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <functional>
#include <list>
#include <map>
#include <optional>
#include <set>
#include <thread>
#include <variant>

#include <spdlog/spdlog.h>

#include "interop/channels.hpp"
#include "server/foxglove_protocol.hpp"
#include "server/http_codec.hpp"
#include "server/metrics.hpp"
#include "server/ws_frames.hpp"
#include "server/ws_protocol.hpp"

namespace hydroarm::server {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;
using nlohmann::json;
using steady = std::chrono::steady_clock;

namespace {

constexpr auto kStallLimit = std::chrono::seconds(5);     // a write outstanding this long: disconnect
constexpr auto kHttpIdle = std::chrono::seconds(30);      // a request must arrive within this
constexpr std::chrono::milliseconds kAcceptBackoffMin{10}, kAcceptBackoffMax{1000};
// Descriptors kept for the store (db, WAL, shm, the writer's), web files, logs.
constexpr rlim_t kReservedDescriptors = 64;
constexpr int kSchema = 1;
// Telemetry kept for clients behind the live edge: 20 s at 1 kHz and real time (a 1 Hz client
// needs 1 s; at a target real-time factor of 20 it still needs 1 s of wall time).
constexpr std::uint64_t kBufferSamples = 20000;
// Samples per telemetry frame (~250 x 45 values x ~20 bytes = 225 kB): a client that fell behind
// gets several frames, never one frame of everything it missed.
constexpr std::uint64_t kMaxFrameSamples = 250;
// Foxglove sessions: the rig-status channel's period, and how often the settings are read to push
// parameter updates to the sessions that watch them (changes by anyone: REST, another session).
constexpr auto kRigStatusPeriod = std::chrono::seconds(1);
constexpr auto kParameterCheckPeriod = std::chrono::seconds(1);
// The I/O thread's nice value when the server may set it (CAP_SYS_NICE or RLIMIT_NICE): on two
// cores shared with a batch worker and the store writer, at nice 0 it waited ~45 % of the time
// runnable (/proc/PID/task/TID/schedstat), and its ticks came late by several ms (issue 15).
// Not SCHED_FIFO: a flood of requests must not starve the handler pool and the store writer.
constexpr int kIoThreadNice = -10;

// Handlers run on these threads, as many as the machine has cores, so the I/O thread only moves
// bytes: a slow handler (trends over thousands of runs, a large download) never holds up the
// stream, health checks or other clients.
constexpr std::size_t kMaxWaitingRequests = 64;  // beyond: 503 (a queue of work bounded by construction)
constexpr std::size_t kMaxDownloads = 8;         // streamed bodies at once (each holds a store connection)

class HandlerPool {
 public:
  explicit HandlerPool(unsigned threads) {
    for (unsigned i = 0; i < std::max(1u, threads); ++i) threads_.emplace_back([this] { run(); });
  }
  ~HandlerPool() {
    {
      std::lock_guard<std::mutex> l(m_);
      stop_ = true;
    }
    cv_.notify_all();
    for (auto& t : threads_) t.join();
  }
  // A new request: refused when kMaxWaitingRequests are waiting.
  bool try_post(std::function<void()> job) { return post(std::move(job), kMaxWaitingRequests); }
  // The next part of a body already being sent (each download has at most one part waiting, and
  // downloads are capped): never refused, or the download would stop half-way.
  void post_continuation(std::function<void()> job) { post(std::move(job), kMaxWaitingRequests + kMaxDownloads); }

 private:
  bool post(std::function<void()> job, std::size_t limit) {
    {
      std::lock_guard<std::mutex> l(m_);
      if (stop_ || q_.size() >= limit) return false;
      q_.push_back(std::move(job));
    }
    cv_.notify_one();
    return true;
  }
  void run() {
    for (;;) {
      std::function<void()> job;
      {
        std::unique_lock<std::mutex> l(m_);
        cv_.wait(l, [this] { return stop_ || !q_.empty(); });
        if (stop_) return;
        job = std::move(q_.front());
        q_.pop_front();
      }
      job();
    }
  }
  std::mutex m_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> q_;
  bool stop_ = false;
  std::vector<std::thread> threads_;
};

// Live connection counts; a Slot holds one for as long as it lives (RAII), so the counts are
// right whichever way a session ends (atomic: a download's slot may end on a handler thread).
struct Counts {
  std::atomic<std::size_t> connections{0}, ws_sessions{0}, downloads{0};
};
class Slot {
 public:
  Slot(Counts& c, std::atomic<std::size_t> Counts::*which) : c_(&c), which_(which) { ++(c_->*which_); }
  Slot(Slot&& o) noexcept : c_(std::exchange(o.c_, nullptr)), which_(o.which_) {}
  Slot(const Slot&) = delete;
  Slot& operator=(const Slot&) = delete;
  Slot& operator=(Slot&&) = delete;
  ~Slot() {
    if (c_) --(c_->*which_);
  }

 private:
  Counts* c_;
  std::atomic<std::size_t> Counts::*which_;
};

// A queued WebSocket message: `head` alone, or head + the samples text shared by every session
// at the same cursor + "}" (sent as three buffers: the samples are never copied per session).
// A binary (Foxglove) frame: head (opcode, subscription id, timestamp) + the message shared by
// every subscriber, no closing brace.
struct Frame {
  std::shared_ptr<const std::string> head, samples;
  bool binary = false;
  std::size_t bytes() const { return head->size() + (samples ? samples->size() + (binary ? 0 : 1) : 0); }
};
constexpr char kFrameClose[] = "}";

// Foxglove messages of one tick by (sample seq, channel id): each encoded once, shared by every
// subscriber.
using MessageCache = std::map<std::pair<std::uint64_t, std::uint32_t>, std::shared_ptr<const std::string>>;

class WsSession;

// The set of live WebSocket sessions (weak pointers).
struct Hub {
  std::vector<std::weak_ptr<WsSession>> sessions;
  void add(const std::shared_ptr<WsSession>& s) { sessions.push_back(s); }
  std::vector<std::shared_ptr<WsSession>> snapshot() {
    std::vector<std::shared_ptr<WsSession>> out;
    std::erase_if(sessions, [&](const std::weak_ptr<WsSession>& w) {
      auto s = w.lock();
      if (!s) return true;
      out.push_back(std::move(s));
      return false;
    });
    return out;
  }
};

// The channels a Foxglove session may subscribe to: events and rig status under fixed ids, the
// sample channels of the rig's columns under ids that are new whenever the columns change
// (the old ones are unadvertised), so an id always means one schema.
struct FoxgloveFeed {
  static constexpr std::uint32_t kEventsChannel = 1, kRigStatusChannel = 2, kFirstSampleChannel = 3;
  std::vector<std::string> columns;
  std::vector<interop::SampleChannel> samples;
  std::map<std::uint32_t, std::size_t> sample_index;  // channel id -> samples[i]
  std::vector<foxglove::Channel> channels;            // everything advertised
  std::set<std::uint32_t> ids;
  std::uint32_t next_id = kFirstSampleChannel;
  std::int64_t fits_from_run = 0;  // rows of this run and later have `columns`
  std::string session_id;          // serverInfo's: one per server start
};

class HttpSession;

// What a new connection may need from the server: the limits, the counts, the idle sessions it
// may evict, the WebSocket hub, the handler pool, the Foxglove channels.
struct Shared {
  Service& service;
  HttpServerLimits limits;
  TransportLimits transport;
  Counts counts;
  Hub hub;
  std::list<std::weak_ptr<HttpSession>> http_sessions;
  HandlerPool* pool = nullptr;
  FoxgloveFeed feed;
  bool parameters_dirty = false;  // a session changed settings: push updates at the next tick
};

// Service::handle catches everything itself; this is for what escapes on the way (bad_alloc).
HttpResponse handle_safely(Service& service, const HttpRequest& in) {
  const auto t0 = steady::now();
  HttpResponse out;
  try {
    out = service.handle(in);
  } catch (const std::exception& e) {
    spdlog::error("{}: {}", in.method, e.what());
    out = problem(500, "", "the server could not handle this request (logged)");
  }
  spdlog::info("{} {} {} {:.1f} ms", in.method, in.target, out.status,
               std::chrono::duration<double, std::milli>(steady::now() - t0).count());
  return out;
}

class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(tcp::socket&& socket, Shared& shared, Slot connection, std::optional<Slot> ws_slot)
      : ws_(std::move(socket)),
        shared_(shared),
        service_(shared.service),
        connection_(std::move(connection)),
        ws_slot_(std::move(ws_slot)),
        queue_budget_(shared.limits.ws_queue_bytes) {
    // Each frame goes out when it is written: with Nagle a small frame waits for the ACK of the
    // one before (up to the peer's delayed-ACK time, 40 ms on Linux) whenever one is in flight.
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().set_option(tcp::no_delay(true), ec);
  }

  template <class Body>
  void do_accept(http::request<Body> req) {
    ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
    ws_.read_message_max(kWsMaxMessageBytes);
    // Foxglove when the client offers its subprotocol (echoed in the answer, RFC 6455 4.2.2);
    // without one, hydroarm's JSON protocol and no Sec-WebSocket-Protocol, as before.
    subprotocol_ = foxglove::pick_subprotocol(std::string(req[http::field::sec_websocket_protocol]));
    if (subprotocol_) {
      ws_.set_option(websocket::stream_base::decorator(
          [p = *subprotocol_](websocket::response_type& res) { res.set(http::field::sec_websocket_protocol, p); }));
      // What the session's state-changing calls carry to Service::handle (token, Origin, Host rules).
      for (auto& [k, v] : codec::to_service_request(req).headers)
        if (k == "host" || k == "origin" || k == "authorization") upgrade_headers_.emplace(k, v);
    }
    ws_.async_accept(req, beast::bind_front_handler(&WsSession::on_accept, shared_from_this()));
  }
  // "json" (hydroarm's protocol) or the Foxglove subprotocol the client chose.
  const char* protocol() const { return subprotocol_ ? subprotocol_->c_str() : "json"; }
  bool foxglove() const { return subprotocol_.has_value(); }
  const foxglove::Subscriptions& subscriptions() const { return subs_; }
  bool watches_parameters() const { return !watch_.empty(); }
  // The settings as parameters (read by the broadcaster): the watched ones that changed.
  void on_parameters(const std::vector<foxglove::Parameter>& all) {
    if (auto changed = watch_.changes(all); !changed.empty()) enqueue_text(foxglove::parameter_values(changed, std::nullopt));
  }
  // The rig's columns changed: their channels are replaced (subscriptions to the old ones end).
  void on_channels(const std::vector<std::uint32_t>& removed, const std::vector<foxglove::Channel>& added) {
    if (!open_ || !foxglove()) return;
    if (!removed.empty()) enqueue_text(foxglove::unadvertise(removed));
    subs_.retain(shared_.feed.ids);
    if (!added.empty()) enqueue_text(foxglove::advertise(added));
  }
  void enqueue_binary(std::string bytes) {
    enqueue(Frame{std::make_shared<const std::string>(std::move(bytes)), nullptr, true});
  }

  // Queues a message (the I/O thread). Over the byte budget the oldest frames not being written
  // go first (counted in `dropped`).
  void enqueue(Frame f) {
    if (!open_) return;
    const std::size_t first_droppable = writing_ ? 1 : 0;  // the front frame's buffers are in flight
    while (queued_bytes_ + f.bytes() > queue_budget_ && queue_.size() > first_droppable) {
      queued_bytes_ -= queue_[first_droppable].bytes();
      queue_.erase(queue_.begin() + static_cast<std::ptrdiff_t>(first_droppable));
      ++dropped_;
      if (metered_) metered_->counters().frames_dropped.fetch_add(1, std::memory_order_relaxed);
    }
    queued_bytes_ += f.bytes();
    queue_.push_back(std::move(f));
    if (!writing_) do_write();
  }
  void enqueue_text(std::string text) { enqueue(Frame{std::make_shared<const std::string>(std::move(text)), nullptr}); }
  // Disconnects a session whose write has been outstanding over kStallLimit (a client that
  // stopped reading; its TCP window is closed). Called by the broadcaster's timer.
  void check_stall(steady::time_point now) {
    if (open_ && writing_ && now - write_started_ > kStallLimit) {
      spdlog::warn("ws: client stalled for {} s; disconnecting", kStallLimit.count());
      open_ = false;
      beast::error_code ec;
      beast::get_lowest_layer(ws_).socket().close(ec);
    }
  }
  const WsClientSettings& settings() const { return settings_; }
  std::uint64_t dropped() const { return dropped_; }
  bool open() const { return open_; }
  std::size_t queued_bytes() const { return queued_bytes_; }
  std::size_t queue_budget() const { return queue_budget_; }
  // Stream bookkeeping of the broadcaster: the next sample seq to send, samples it missed
  // because it fell behind the buffer.
  std::optional<std::uint64_t> cursor;
  std::uint64_t skipped = 0;
  std::optional<std::uint64_t> pending_since;  // the tick its frame became due, until it is sent (send_now)
  std::optional<std::uint64_t> last_time_ns;  // Foxglove: the last time frame's

 private:
  void on_accept(beast::error_code ec) {
    if (ec) return;
    if (!ws_slot_) {  // over the session cap: say so in the close code, then go
      // Waiting at most 1 s for the peer's close frame: a flood of sessions must not hold the
      // connection slots HTTP needs for the length of a normal close handshake.
      websocket::stream_base::timeout t{};
      t.handshake_timeout = std::chrono::seconds(1);
      t.idle_timeout = websocket::stream_base::none();
      t.keep_alive_pings = false;
      ws_.set_option(t);
      ws_.async_close(websocket::close_reason(websocket::close_code::try_again_later, "too many WebSocket sessions"),
                      [self = shared_from_this()](beast::error_code) {});
      return;
    }
    open_ = true;
    metered_.emplace(service_.metrics().ws(protocol()));
    if (foxglove()) return start_foxglove();
    const RigStatus st = service_.rig().status();
    json hello = {{"type", "hello"},
                  {"schema_version", kSchema},
                  {"channels", {"telemetry", "run_status", "event", "sweep_progress"}},
                  {"telemetry_rate_hz", settings_.rate_hz},
                  {"run", st.running ? json(st.run_id) : json(nullptr)},
                  {"columns", service_.rig().columns()}};
    enqueue_text(hello.dump());
    do_read();
  }
  void do_read() { ws_.async_read(buffer_, beast::bind_front_handler(&WsSession::on_read, shared_from_this())); }
  void on_read(beast::error_code ec, std::size_t) {
    if (ec) {  // closed, or a message over kWsMaxMessageBytes (Beast has sent close 1009)
      open_ = false;
      return;
    }
    const std::string text = beast::buffers_to_string(buffer_.data());
    buffer_.consume(buffer_.size());
    if (foxglove()) {
      on_foxglove_message(text, ws_.got_binary());
      return do_read();
    }
    if (auto err = apply_client_message(text, settings_))
      enqueue_text(json{{"type", "error"}, {"detail", *err}}.dump(-1, ' ', false, json::error_handler_t::replace));
    do_read();
  }
  void do_write() {
    writing_ = true;
    write_started_ = steady::now();
    const Frame& f = queue_.front();
    ws_.text(!f.binary);
    out_[0] = asio::buffer(*f.head);
    out_n_ = 1;
    if (f.samples) {
      out_[1] = asio::buffer(*f.samples);
      out_n_ = 2;
      if (!f.binary) out_[out_n_++] = asio::buffer(kFrameClose, 1);
    }
    ws_.async_write(std::span<const asio::const_buffer>(out_.data(), out_n_),
                    beast::bind_front_handler(&WsSession::on_write, shared_from_this()));
  }
  void on_write(beast::error_code ec, std::size_t) {
    writing_ = false;
    if (ec) {
      open_ = false;
      return;
    }
    queued_bytes_ -= queue_.front().bytes();
    queue_.pop_front();
    if (metered_) metered_->counters().frames_sent.fetch_add(1, std::memory_order_relaxed);
    if (!queue_.empty()) do_write();
  }

  // ---- the Foxglove WebSocket protocol (server/foxglove_protocol.hpp) ----
  void start_foxglove() {
    enqueue_text(foxglove::server_info(shared_.feed.session_id));
    enqueue_text(foxglove::advertise(shared_.feed.channels));
    enqueue_text(foxglove::advertise_services());
    do_read();
  }
  // Every client message is answered or applied; a bad one gets a status error, the connection stays.
  void on_foxglove_message(const std::string& bytes, bool binary) {
    try {
      const foxglove::ClientRequest req = binary ? foxglove::parse_binary(bytes) : foxglove::parse_text(bytes);
      std::visit([this](const auto& r) { apply(r); }, req);
    } catch (const foxglove::ProtocolError& e) {
      send_error(e.what());
    }
  }
  void send_error(const std::string& message) { enqueue_text(foxglove::status(foxglove::StatusLevel::error, message)); }
  void apply(const foxglove::Subscribe& s) { subs_.apply(s, shared_.feed.ids); }
  void apply(const foxglove::Unsubscribe& u) { subs_.apply(u); }
  // Watched from now on; the current values are sent at once (the client's starting point).
  void apply(const foxglove::SubscribeParameterUpdates& s) {
    watch_.subscribe(s.names);
    on_pool({{"GET", "/api/rig", ""}}, [names = s.names](WsSession& self, const std::vector<HttpResponse>& r) {
      if (auto now = self.watch_.record(foxglove::parameters_of_rig(r[0]), names); !now.empty())
        self.enqueue_text(foxglove::parameter_values(now, std::nullopt));
    });
  }
  void apply(const foxglove::UnsubscribeParameterUpdates& u) { watch_.unsubscribe(u.names); }
  void apply(const foxglove::GetParameters& g) {
    on_pool({{"GET", "/api/rig", ""}}, [g](WsSession& self, const std::vector<HttpResponse>& r) {
      self.enqueue_text(foxglove::parameter_values(foxglove::select(foxglove::parameters_of_rig(r[0]), g.names), g.id));
    });
  }
  // PATCH /api/rig with the parameters as its body: the same validation, token and Origin rules;
  // refused as a whole (nothing changes) with a status naming the field and the range.
  void apply(const foxglove::SetParameters& s) {
    const nlohmann::json patch = foxglove::patch_of(s.parameters);
    std::vector<std::string> names;
    for (const auto& p : s.parameters) names.push_back(p.name);
    on_pool({{"PATCH", "/api/rig", patch.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace)}, {"GET", "/api/rig", ""}},
            [names, id = s.id](WsSession& self, const std::vector<HttpResponse>& r) {
              if (r[0].status != 200) self.send_error("setParameters " + foxglove::failure_message(r[0]));
              else self.shared_.parameters_dirty = true;
              if (id) self.enqueue_text(foxglove::parameter_values(foxglove::select(foxglove::parameters_of_rig(r[1]), names), id));
            });
  }
  // POST /api/runs, POST /api/runs/{id}/stop: the REST checks; a refusal is a serviceCallFailure.
  void apply(const foxglove::ServiceCall& c) {
    const RigStatus st = service_.rig().status();
    foxglove::RestCall call;
    try {
      call = foxglove::rest_call(c, st.running ? std::optional<std::int64_t>(st.run_id) : std::nullopt);
    } catch (const foxglove::ProtocolError& e) {
      return enqueue_text(foxglove::service_call_failure(c.service_id, c.call_id, e.what()));
    }
    on_pool({call}, [c](WsSession& self, const std::vector<HttpResponse>& r) {
      if (r[0].status / 100 == 2)
        self.enqueue_binary(foxglove::service_call_response(c.service_id, c.call_id, interop::kMessageEncoding, r[0].body));
      else
        self.enqueue_text(foxglove::service_call_failure(c.service_id, c.call_id, foxglove::failure_message(r[0])));
    });
  }
  // REST calls run on the handler pool (a PATCH builds the closed loop it describes: milliseconds),
  // then `done` with their answers back on this session's executor.
  using PoolDone = std::function<void(WsSession&, const std::vector<HttpResponse>&)>;
  void on_pool(std::vector<foxglove::RestCall> calls, PoolDone done) {
    auto job = [self = shared_from_this(), calls = std::move(calls), done = std::move(done)]() mutable {
      std::vector<HttpResponse> answers;
      for (const auto& c : calls)
        answers.push_back(handle_safely(self->service_, foxglove::rest_request(c, self->upgrade_headers_)));
      auto executor = self->ws_.get_executor();
      asio::post(executor, [self = std::move(self), answers = std::move(answers), done = std::move(done)] {
        if (self->open_) done(*self, answers);
      });
    };
    if (!shared_.pool->try_post(std::move(job)))
      send_error(std::to_string(kMaxWaitingRequests) + " requests are waiting to be handled; try again later");
  }

  websocket::stream<beast::tcp_stream> ws_;
  Shared& shared_;
  Service& service_;
  Slot connection_;
  std::optional<Slot> ws_slot_;  // none: over the session cap
  std::size_t queue_budget_;
  beast::flat_buffer buffer_;
  std::deque<Frame> queue_;
  std::size_t queued_bytes_ = 0;
  std::array<asio::const_buffer, 3> out_{};
  std::size_t out_n_ = 0;
  bool writing_ = false, open_ = false;
  steady::time_point write_started_{};
  std::uint64_t dropped_ = 0;
  WsClientSettings settings_;
  // The metrics' protocol label (metrics.hpp kWsProtocols) and this open session's count in it.
  std::optional<WsClientCount> metered_;
  std::optional<std::string> subprotocol_;  // set: a Foxglove session
  std::map<std::string, std::string> upgrade_headers_;
  foxglove::Subscriptions subs_;
  foxglove::ParameterWatch watch_;
};

// A streamed body being sent: its source and the download slot it holds.
struct Download {
  std::function<bool(std::string&)> next;
  Slot slot;
  bool chunked;  // false for an HTTP/1.0 client: raw parts, the close ends the body
};

class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket&& socket, Shared& shared, Slot slot)
      : stream_(std::move(socket)), shared_(shared), slot_(std::move(slot)) {}
  void run() { do_read(); }
  // Waiting for a request (not handling one): may be closed to make room at the cap.
  bool idle() const { return waiting_; }
  steady::time_point idle_since() const { return idle_since_; }
  void evict() {
    beast::error_code ec;
    stream_.socket().close(ec);
  }

 private:
  void do_read() {
    parser_.emplace();
    codec::configure(*parser_, shared_.transport);
    stream_.expires_after(kHttpIdle);
    waiting_ = true;
    idle_since_ = steady::now();
    http::async_read_header(stream_, buffer_, *parser_,
                            beast::bind_front_handler(&HttpSession::on_header, shared_from_this()));
  }
  void on_header(beast::error_code ec, std::size_t) {
    waiting_ = false;
    if (ec) return on_error(ec);
    if (auto err = codec::check_header(*parser_, shared_.transport)) return write(*err, false, false, 11);
    http::async_read(stream_, buffer_, *parser_, beast::bind_front_handler(&HttpSession::on_read, shared_from_this()));
  }
  void on_error(beast::error_code ec) {
    if (ec == http::error::end_of_stream) {
      stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
      return;
    }
    // Framing errors get their 4xx before the close; network errors and timeouts just close.
    if (ec.category() == http::make_error_code(http::error::bad_target).category() && ec != http::error::partial_message) {
      write(codec::framing_error(ec, *parser_, shared_.transport), false, false, 11);
    }
  }
  void on_read(beast::error_code ec, std::size_t) {
    if (ec) return on_error(ec);
    auto req = parser_->release();
    if (websocket::is_upgrade(req) && req.target() == "/ws") {
      if (!codec::valid_websocket_key(req[http::field::sec_websocket_key]))
        return write(problem(400, "", "Sec-WebSocket-Key must be 16 bytes in base64 (RFC 6455 4.1)", "sec-websocket-key"),
                     false, false, req.version());
      auto& c = shared_.counts;
      std::optional<Slot> ws_slot;
      if (c.ws_sessions < shared_.limits.max_ws_sessions) ws_slot.emplace(c, &Counts::ws_sessions);
      else spdlog::warn("ws: {} sessions open (the cap); closing a new one with 1013", c.ws_sessions.load());
      auto ws = std::make_shared<WsSession>(stream_.release_socket(), shared_, std::move(slot_), std::move(ws_slot));
      shared_.hub.add(ws);
      ws->do_accept(std::move(req));
      return;
    }
    const bool head = req.method() == http::verb::head, keep_alive = req.keep_alive();
    const unsigned version = req.version();
    // Handled on the pool; the answer comes back to this session's executor to be written.
    auto job = [self = shared_from_this(), in = codec::to_service_request(req), head, keep_alive, version]() mutable {
      HttpResponse out = handle_safely(self->shared_.service, in);
      auto executor = self->stream_.get_executor();
      asio::post(executor, [self = std::move(self), out = std::move(out), head, keep_alive, version]() mutable {
        self->write(std::move(out), head, keep_alive, version);
      });
    };
    if (!shared_.pool->try_post(std::move(job)))
      write(problem(503, "", std::to_string(kMaxWaitingRequests) + " requests are waiting to be handled; try again later"),
            head, false, version);
  }
  void write(HttpResponse r, bool head, bool keep_alive, unsigned version) {
    if (r.stream) {
      if (shared_.counts.downloads < kMaxDownloads) return write_stream(std::move(r), head, keep_alive, version);
      r = problem(503, "", std::to_string(kMaxDownloads) + " downloads are in progress; try again later");
    }
    auto res = std::make_shared<http::response<http::string_body>>(codec::to_beast_response(r, head, version, keep_alive));
    stream_.expires_after(kHttpIdle);
    http::async_write(stream_, *res, [self = shared_from_this(), res](beast::error_code ec, std::size_t) {
      if (ec) return;
      self->finish_response(res->keep_alive());
    });
  }
  void finish_response(bool keep_alive) {
    beast::error_code ec;
    if (!keep_alive) {
      stream_.socket().shutdown(tcp::socket::shutdown_send, ec);
      return;
    }
    do_read();
  }
  // A body of unknown size, chunked: the pool makes a part, this thread writes it, and only then
  // is the next part made, so a download of any size holds one part (~64 KiB) in memory.
  // An HTTP/1.0 client knows no chunks: it gets the parts as they are, and the close ends the body.
  void write_stream(HttpResponse r, bool head, bool keep_alive, unsigned version) {
    const bool chunked = version >= 11;
    if (!chunked) keep_alive = false;
    auto res = std::make_shared<http::response<http::empty_body>>(static_cast<http::status>(r.status), 11);
    res->set(http::field::server, std::string("hydroarm/") + kVersion);
    res->set(http::field::content_type, r.content_type);
    res->set(http::field::cache_control, "no-store");
    for (const auto& [k, v] : r.headers) res->set(k, v);
    res->keep_alive(keep_alive);
    res->chunked(chunked);
    auto sr = std::make_shared<http::response_serializer<http::empty_body>>(*res);
    auto dl = std::make_shared<Download>(Download{std::move(r.stream), Slot(shared_.counts, &Counts::downloads), chunked});
    stream_.expires_after(kHttpIdle);
    http::async_write_header(stream_, *sr, [self = shared_from_this(), res, sr, dl, head, keep_alive](beast::error_code ec, std::size_t) {
      if (ec) return;
      if (head) return self->finish_response(keep_alive);
      self->next_part(dl, keep_alive);
    });
  }
  void next_part(const std::shared_ptr<Download>& dl, bool keep_alive) {
    shared_.pool->post_continuation([self = shared_from_this(), dl, keep_alive]() mutable {
      auto part = std::make_shared<std::string>();
      bool more = false, failed = false;
      try {
        more = dl->next(*part);
      } catch (const std::exception& e) {
        spdlog::error("download failed part-way: {}", e.what());
        failed = true;
      }
      auto executor = self->stream_.get_executor();
      asio::post(executor, [self = std::move(self), dl = std::move(dl), part, more, failed, keep_alive] {
        if (failed) {  // the status is sent: close, so the client sees a body cut short, never a silent end
          beast::error_code e;
          self->stream_.socket().close(e);
          return;
        }
        self->write_part(dl, part, more, keep_alive);
      });
    });
  }
  void write_part(const std::shared_ptr<Download>& dl, const std::shared_ptr<std::string>& part, bool more, bool keep_alive) {
    auto after = [self = shared_from_this(), dl, more, keep_alive](beast::error_code ec) {
      if (ec) return;
      if (more) return self->next_part(dl, keep_alive);
      if (!dl->chunked) return self->finish_response(false);
      self->stream_.expires_after(kHttpIdle);
      asio::async_write(self->stream_, http::make_chunk_last(), [self, keep_alive](beast::error_code e, std::size_t) {
        if (!e) self->finish_response(keep_alive);
      });
    };
    if (part->empty()) return after({});  // an empty chunk would read as the last one
    stream_.expires_after(kHttpIdle);
    auto done = [part, after](beast::error_code ec, std::size_t) { after(ec); };
    if (dl->chunked) asio::async_write(stream_, http::make_chunk(asio::buffer(*part)), std::move(done));
    else asio::async_write(stream_, asio::buffer(*part), std::move(done));
  }

  beast::tcp_stream stream_;
  Shared& shared_;
  Slot slot_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  bool waiting_ = false;
  steady::time_point idle_since_{};
};

}  // namespace

struct HttpServer::Impl {
  // Declared first, destroyed last: the handlers still queued in ioc hold sessions that count
  // themselves out of shared.counts when they go.
  Shared shared;
  asio::io_context ioc{1};
  tcp::acceptor acceptor{ioc};
  asio::steady_timer tick{ioc}, accept_retry{ioc};
  asio::signal_set signals{ioc, SIGINT, SIGTERM};
  steady::duration accept_backoff = kAcceptBackoffMin;
  std::uint64_t accept_errors = 0, refused = 0, evicted = 0;
  steady::time_point last_accept_log{};
  std::int64_t last_run = -1;
  std::string last_status;
  // Telemetry not yet sent to every client: sample seq buffer_first + k is buffer[k]. Each client
  // has its own cursor, so a client at any rate gets every sample since its previous frame.
  std::deque<TelemetrySample> buffer;
  std::uint64_t buffer_first = 0;
  steady::time_point last_rig_status{}, last_parameter_check{};
  bool parameter_check_pending = false;
  // The broadcaster's tick grid: tick n is due at tick_origin + n ms (kTickHz, frame_due); the last one run.
  const steady::time_point tick_origin = steady::now();
  std::uint64_t last_tick = 0;

  // Declared last, destroyed first: its threads post into ioc until they are joined.
  HandlerPool pool{std::thread::hardware_concurrency()};

  Impl(Service& s, HttpServerLimits lim) : shared{s, lim, {}, {}, {}, {}, nullptr, {}, false} {
    shared.pool = &pool;
    shared.transport.max_body_bytes = s.config().max_body_bytes;
    // The cap must leave descriptors for the store and files, whatever the limit is set to.
    rlimit rl{};
    if (getrlimit(RLIMIT_NOFILE, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY) {
      const rlim_t room = rl.rlim_cur > 2 * kReservedDescriptors ? rl.rlim_cur - kReservedDescriptors : rl.rlim_cur / 2;
      shared.limits.max_connections = std::min<std::size_t>(shared.limits.max_connections, room);
    }
    shared.limits.max_ws_sessions = std::min(shared.limits.max_ws_sessions, shared.limits.max_connections);
    shared.feed.session_id = "hydroarm-" + std::to_string(std::chrono::duration_cast<std::chrono::milliseconds>(
                                                              std::chrono::system_clock::now().time_since_epoch())
                                                              .count());
  }

  void accept() {
    acceptor.async_accept(asio::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
      if (!acceptor.is_open()) return;
      if (ec) {  // EMFILE, ENFILE, ENOBUFS...: wait instead of spinning on a queue we cannot take from
        ++accept_errors;
        if (steady::now() - last_accept_log > std::chrono::seconds(1)) {
          spdlog::warn("accept: {} ({} errors so far); retrying in {} ms", ec.message(), accept_errors,
                       std::chrono::duration_cast<std::chrono::milliseconds>(accept_backoff).count());
          last_accept_log = steady::now();
        }
        accept_retry.expires_after(accept_backoff);
        accept_backoff = std::min<steady::duration>(2 * accept_backoff, kAcceptBackoffMax);
        accept_retry.async_wait([this](beast::error_code e) {
          if (!e) accept();
        });
        return;
      }
      accept_backoff = kAcceptBackoffMin;
      on_connection(std::move(socket));
      accept();
    });
  }

  void on_connection(tcp::socket socket) {
    auto& s = shared;
    std::erase_if(s.http_sessions, [](const std::weak_ptr<HttpSession>& w) { return w.expired(); });
    if (s.counts.connections >= s.limits.max_connections && !evict_idle()) {
      // Nothing to make room with: a short answer (a fresh socket's send buffer takes it at once).
      ++refused;
      if (refused % 100 == 1) spdlog::warn("{} connections open (the cap); answering 503", s.counts.connections.load());
      const HttpResponse r = problem(503, "", "the server has " + std::to_string(s.counts.connections.load()) +
                                                  " connections open, its limit; try again later");
      std::ostringstream os;
      auto res = codec::to_beast_response(r, false, 11, false);
      res.set(http::field::retry_after, "1");
      os << res;
      beast::error_code ec;
      socket.non_blocking(true, ec);
      asio::write(socket, asio::buffer(os.str()), ec);
      socket.shutdown(tcp::socket::shutdown_both, ec);
      socket.close(ec);
      return;
    }
    auto session = std::make_shared<HttpSession>(std::move(socket), s, Slot(s.counts, &Counts::connections));
    s.http_sessions.push_back(session);
    session->run();
  }

  // Closes the connection that has waited longest for a request (a keep-alive client reconnects
  // for its next request; an attacker holding idle connections loses them first).
  bool evict_idle() {
    std::shared_ptr<HttpSession> oldest;
    for (auto& w : shared.http_sessions)
      if (auto s = w.lock(); s && s->idle() && (!oldest || s->idle_since() < oldest->idle_since())) oldest = s;
    if (!oldest) return false;
    ++evicted;
    oldest->evict();
    return true;
  }

  // 1 kHz tick (kTickHz, absolute deadlines): gather the rig's samples; each client gets frames
  // on the ticks its rate makes due (frame_due: the same ticks for every client at one rate, so
  // their frames are encoded once).
  void on_tick() {
    const std::uint64_t fresh_from = buffer_first + buffer.size();  // samples from here came in this tick
    auto fresh = service().rig().telemetry().drain();
    buffer.insert(buffer.end(), std::make_move_iterator(fresh.begin()), std::make_move_iterator(fresh.end()));
    const RigStatus st = service().rig().status();
    const auto sessions = shared.hub.snapshot();
    const auto now = steady::now();
    for (auto& s : sessions) s->check_stall(now);
    auto to_all = [&](const json& msg) {  // every JSON-protocol session
      auto text = std::make_shared<const std::string>(msg.dump(-1, ' ', false, json::error_handler_t::replace));
      for (auto& s : sessions)
        if (!s->foxglove()) s->enqueue(Frame{text, nullptr});
    };
    if (st.run_id != last_run || st.status != last_status) {
      last_run = st.run_id;
      last_status = st.status;
      to_all({{"type", "run_status"}, {"run_id", st.run_id ? json(st.run_id) : json(nullptr)}, {"status", st.status},
              {"columns", service().rig().columns()}});
      refresh_feed(st, sessions);
    }
    for (auto& ev : service().rig().drain_events()) {
      publish(sessions, FoxgloveFeed::kEventsChannel, interop::seconds_to_ns(ev.value("t_s", 0.0)),
              interop::event_message(ev.value("t_s", 0.0), ev.value("kind", std::string()), ev.value("data", json::object()))
                  .dump(-1, ' ', false, json::error_handler_t::replace));
      ev["type"] = "event";
      to_all(ev);
    }
    // Sweeps: the service throttles (<= 2 per second per sweep, the final one always); each
    // session's bounded queue drops its oldest frames as for every other message.
    for (const auto& progress : service().drain_sweep_progress()) to_all(progress);
    if (now - last_rig_status >= kRigStatusPeriod) {
      last_rig_status = now;
      publish(sessions, FoxgloveFeed::kRigStatusChannel, interop::seconds_to_ns(st.pacing.sim_time_s),
              foxglove::rig_status_message(st));
    }
    check_parameters(sessions, now);
    const std::uint64_t end = buffer_first + buffer.size();
    // The samples array of one (first sample, decimation, last sample) is encoded once per tick
    // and shared by all its clients.
    TelemetryFrames encoded;
    MessageCache messages;
    // This tick's number by wall time (a late tick skips numbers; frame_due sees them).
    constexpr auto kTick = std::chrono::microseconds(1000000 / kTickHz);
    const auto tick_now = static_cast<std::uint64_t>((now - tick_origin) / kTick);
    const std::uint64_t tick_prev = std::exchange(last_tick, tick_now);
    // Foxglove sessions are served every kFoxgloveTicks ticks (5 ms), as before.
    const bool foxglove_tick = tick_now / kFoxgloveTicks != tick_prev / kFoxgloveTicks;
    for (auto& s : sessions) {
      if (!s->open()) continue;
      if (s->foxglove()) {
        if (foxglove_tick) stream_foxglove(*s, end, messages);
        continue;
      }
      if (!s->cursor) s->cursor = end;  // a new client starts at the live edge
      // Due on its rate's ticks; sent when its newest (decimated) sample has just come in.
      if (frame_due(tick_prev, tick_now, s->settings().rate_hz) && !s->pending_since) s->pending_since = tick_now;
      if (!s->pending_since ||
          !send_now(*s->cursor, fresh_from, end, static_cast<std::uint64_t>(s->settings().every), tick_now - *s->pending_since,
                    s->settings().rate_hz))
        continue;
      s->pending_since.reset();
      if (*s->cursor < buffer_first) {  // older than the buffer keeps (kBufferSamples)
        s->skipped += buffer_first - *s->cursor;
        s->cursor = buffer_first;
      }
      const auto every = static_cast<std::uint64_t>(s->settings().every);
      // Frames of at most kMaxFrameSamples until the client is at the live edge, or its queue
      // is half full (then its cursor waits: what falls out of the buffer counts as skipped).
      while (s->queued_bytes() < s->queue_budget() / 2) {
        const std::uint64_t from = *s->cursor;
        const std::uint64_t first = from + (every - from % every) % every;  // decimation by stream seq
        if (first >= end) break;
        // One run per frame (its columns): stop at the first sample of a later run.
        const std::int64_t run = buffer[first - buffer_first].run_id;
        const std::uint64_t cap = first + kMaxFrameSamples * every;
        std::uint64_t stop = first;
        while (stop < end && stop < cap && buffer[stop - buffer_first].run_id == run) ++stop;
        s->cursor = stop;
        const std::uint64_t newest = first + (stop - 1 - first) / every * every;  // the frame's last sample
        const TelemetrySample& last = buffer[newest - buffer_first];
        auto frame = encoded.get(
            first, s->settings().every, stop, s->dropped(), s->skipped,
            [&] {
              json rows = json::array();
              for (std::uint64_t k = first; k < stop; k += every) rows.push_back(buffer[k - buffer_first].values);
              return rows.dump(-1, ' ', false, json::error_handler_t::replace);
            },
            [&] {
              return TelemetryHead{last.run_id,         s->settings().every,         last.wall_s,
                                   s->dropped(),        s->skipped,                  st.telemetry_dropped,
                                   st.pacing.realtime_factor, st.pacing.jitter_p99_us};
            });
        s->enqueue(Frame{std::move(frame.head), std::move(frame.samples)});
      }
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
    // The next tick on the grid (no drift from the work above; after a stall, no burst of
    // catch-up ticks: the skipped numbers are seen by frame_due). Without a JSON-protocol
    // session, the next 5 ms one (idle at 1 kHz the I/O thread used 3.8 % of a core, at 200 Hz 0.6 %).
    const bool json_sessions = std::any_of(sessions.begin(), sessions.end(), [](const auto& s) { return s->open() && !s->foxglove(); });
    const std::int64_t step = json_sessions ? 1 : kFoxgloveTicks;
    const std::int64_t next = ((steady::now() - tick_origin) / kTick / step + 1) * step;
    tick.expires_at(tick_origin + kTick * next);
    tick.async_wait([this](beast::error_code ec) {
      if (!ec) on_tick();
    });
  }
  Service& service() { return shared.service; }

  // ---- Foxglove sessions ----
  // The channels of the rig's columns, rebuilt when they change (a run with other estimates).
  void refresh_feed(const RigStatus& st, const std::vector<std::shared_ptr<WsSession>>& sessions) {
    FoxgloveFeed& f = shared.feed;
    std::vector<std::string> columns = service().rig().columns();
    // Before the rig's first run: the next run's columns, so a client sees the channels it will
    // get (they change, re-advertised, if a PATCH changes what the next run estimates).
    if (columns.empty()) columns = service().next_run_columns();
    if (!f.channels.empty() && columns == f.columns) return;
    std::vector<std::uint32_t> removed;
    for (const auto& [id, i] : f.sample_index) removed.push_back(id);
    f.columns = std::move(columns);
    f.samples.clear();
    f.sample_index.clear();
    try {
      f.samples = interop::sample_channels(f.columns);
    } catch (const std::invalid_argument& e) {  // columns without the plant state (never expected)
      spdlog::debug("foxglove: no sample channels: {}", e.what());
    }
    f.channels = {{FoxgloveFeed::kEventsChannel, interop::event_channel()},
                  {FoxgloveFeed::kRigStatusChannel, interop::rig_status_channel()}};
    std::vector<foxglove::Channel> added;
    for (std::size_t i = 0; i < f.samples.size(); ++i) {
      const std::uint32_t id = f.next_id++;
      f.sample_index[id] = i;
      added.push_back({id, f.samples[i].spec});
      f.channels.push_back(added.back());
    }
    f.ids.clear();
    for (const auto& c : f.channels) f.ids.insert(c.id);
    // The running run has these columns; before it starts, the next one will.
    f.fits_from_run = st.running ? st.run_id : st.run_id + 1;
    for (auto& s : sessions) s->on_channels(removed, added);
  }
  // One message on a channel not made from rows (events, rig status) to its subscribers.
  void publish(const std::vector<std::shared_ptr<WsSession>>& sessions, std::uint32_t channel, std::uint64_t time_ns,
               std::string message) {
    auto text = std::make_shared<const std::string>(std::move(message));
    for (auto& s : sessions) {
      if (!s->open() || !s->foxglove()) continue;
      for (const auto& [sub, ch] : s->subscriptions().by_id())
        if (ch == channel)
          s->enqueue(Frame{std::make_shared<const std::string>(foxglove::message_data_header(sub, time_ns)), text, true});
    }
  }
  // A session's samples since its cursor, each subscribed channel's message stamped with the
  // sample's simulated time (encoded once per tick and shared), then a time frame. Bounded like
  // the JSON protocol: at most kMaxFrameSamples per tick, none while the queue is half full.
  void stream_foxglove(WsSession& s, std::uint64_t end, MessageCache& messages) {
    const FoxgloveFeed& f = shared.feed;
    if (!s.cursor) s.cursor = end;
    if (*s.cursor < buffer_first) {
      s.skipped += buffer_first - *s.cursor;
      s.cursor = buffer_first;
    }
    bool any = false;
    for (const auto& [sub, ch] : s.subscriptions().by_id()) any = any || f.sample_index.count(ch);
    if (!any) s.cursor = end;  // nothing from rows to send: the time frame alone
    std::optional<std::uint64_t> newest_ns;
    for (std::uint64_t n = 0; *s.cursor < end && n < kMaxFrameSamples && s.queued_bytes() < s.queue_budget() / 2; ++n) {
      const std::uint64_t seq = (*s.cursor)++;
      const TelemetrySample& row = buffer[seq - buffer_first];
      if (row.run_id < f.fits_from_run || row.values.size() != f.columns.size()) continue;  // other columns
      newest_ns = interop::sample_time_ns(row.values);
      for (const auto& [sub, ch] : s.subscriptions().by_id()) {
        const auto it = f.sample_index.find(ch);
        if (it == f.sample_index.end()) continue;
        auto& msg = messages[{seq, ch}];
        if (!msg) msg = std::make_shared<const std::string>(interop::sample_message(f.samples[it->second], row.values));
        s.enqueue(Frame{std::make_shared<const std::string>(foxglove::message_data_header(sub, *newest_ns)), msg, true});
      }
    }
    if (!any && end > buffer_first && buffer.back().run_id >= f.fits_from_run && buffer.back().values.size() == f.columns.size())
      newest_ns = interop::sample_time_ns(buffer.back().values);
    if (newest_ns && newest_ns != s.last_time_ns) {
      s.last_time_ns = newest_ns;
      s.enqueue_binary(foxglove::time_frame(*newest_ns));
    }
  }
  // Once a second (at once after a session's setParameters), when a session watches parameters:
  // the settings read on the pool, the changes pushed to each watcher.
  void check_parameters(const std::vector<std::shared_ptr<WsSession>>& sessions, steady::time_point now) {
    if (parameter_check_pending || (now - last_parameter_check < kParameterCheckPeriod && !shared.parameters_dirty)) return;
    if (std::none_of(sessions.begin(), sessions.end(), [](const auto& s) { return s->foxglove() && s->watches_parameters(); }))
      return;
    last_parameter_check = now;
    shared.parameters_dirty = false;
    parameter_check_pending = true;
    const bool posted = pool.try_post([this] {
      HttpResponse r = service().handle(HttpRequest{"GET", "/api/rig", "", {}});  // not logged: once a second
      asio::post(ioc, [this, r = std::move(r)] {
        parameter_check_pending = false;
        const auto all = foxglove::parameters_of_rig(r);
        for (auto& s : shared.hub.snapshot())
          if (s->open() && s->foxglove()) s->on_parameters(all);
      });
    });
    if (!posted) parameter_check_pending = false;
  }
};

HttpServer::HttpServer(Service& service, const std::string& host, unsigned short port, HttpServerLimits limits)
    : impl_(std::make_unique<Impl>(service, limits)) {
  const tcp::endpoint ep(asio::ip::make_address(host), port);
  impl_->acceptor.open(ep.protocol());
  impl_->acceptor.set_option(asio::socket_base::reuse_address(true));
  impl_->acceptor.bind(ep);
  impl_->acceptor.listen(asio::socket_base::max_listen_connections);
}

HttpServer::~HttpServer() = default;

unsigned short HttpServer::port() const { return impl_->acceptor.local_endpoint().port(); }

const HttpServerLimits& HttpServer::limits() const { return impl_->shared.limits; }

void HttpServer::run(bool handle_signals) {
  if (handle_signals)
    impl_->signals.async_wait([this](beast::error_code ec, int sig) {
      if (!ec) spdlog::info("signal {}: shutting down", sig);
      stop();
    });
  // This thread only (Linux: setpriority on a thread id); threads started before keep theirs.
  if (setpriority(PRIO_PROCESS, static_cast<id_t>(gettid()), kIoThreadNice) == 0)
    spdlog::info("I/O thread at nice {}", kIoThreadNice);
  else
    spdlog::info("I/O thread at the default priority (nice {} not allowed: {})", kIoThreadNice, std::strerror(errno));
  impl_->accept();
  impl_->on_tick();
  impl_->ioc.run();
}

void HttpServer::stop() {
  asio::post(impl_->ioc, [this] {
    beast::error_code ec;
    impl_->acceptor.close(ec);
    impl_->tick.cancel();
    impl_->accept_retry.cancel();
    impl_->signals.cancel();
    impl_->ioc.stop();
  });
}

}  // namespace hydroarm::server
