// WebSocket latency load client for hydroarm-server (a benchmark, run on purpose; not a test):
//
//   build/bench/ws_latency --port P [--host 127.0.0.1] [--clients 50] [--rate 50] [--every 10]
//                          [--seconds 30] [--warmup 2] [--json]
//
// Opens N WebSocket connections to /ws, subscribes each as the dashboard does
// ({"type": "subscribe", "rate_hz": R, "every": N}, web/js/stream.js), and for every telemetry
// frame takes latency = receive wall time - the frame's newest_sample_wall_s. The server stamps
// that with the system clock (server/run_sinks.cpp, TelemetrySink::sample), so this client reads
// std::chrono::system_clock too, right when the read completes and before anything is parsed.
// One thread, async reads: the head of a frame is scanned for the three fields it needs (no JSON
// parse of the samples), so 50 clients at 50 Hz cost it a few % of a core (it prints its own CPU).
// Reports latency p50/p99/max over all frames after the warm-up, frames per client, the server's
// `dropped` and `skipped_samples`, disconnects, and per-client minima/p99. --json: one JSON line.
#include <sys/resource.h>

#include <algorithm>
#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <charconv>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <CLI/CLI.hpp>

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace websocket = beast::websocket;
using tcp = asio::ip::tcp;

namespace {

double wall_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The number after "key": in the frame's head (nlohmann writes no spaces), or NaN.
double field(std::string_view text, std::string_view key) {
  const std::string needle = "\"" + std::string(key) + "\":";
  const auto at = text.find(needle);
  if (at == std::string_view::npos) return std::nan("");
  const char* p = text.data() + at + needle.size();
  double v = 0;
  auto [end, ec] = std::from_chars(p, text.data() + text.size(), v);
  return ec == std::errc() ? v : std::nan("");
}

struct Options {
  std::string host = "127.0.0.1";
  unsigned short port = 8080;
  int clients = 50;
  double rate = 50;
  int every = 10;
  double seconds = 30, warmup = 2;
  bool json = false;
};

// Per frame (one newest_sample_wall_s, received by many clients): the first and last receipt.
// The first receipt's latency is the server's part (the sample's age when its frame was built,
// the I/O thread's wake-up, the first write); last - first is the fan-out over the sessions
// (and this client's reading of them).
using Receipts = std::map<double, std::pair<double, double>>;

struct Stats {
  std::vector<double> lat;  // seconds, after the warm-up
  long frames = 0, other = 0;
  double dropped = 0, skipped = 0;
  int disconnects = 0;
  bool connected = false;
};

class Client : public std::enable_shared_from_this<Client> {
 public:
  Client(asio::io_context& ioc, const Options& o, double measure_from, Stats& st, Receipts& receipts)
      : ws_(ioc), o_(o), measure_from_(measure_from), st_(st), receipts_(receipts) {}
  void start(const tcp::resolver::results_type& eps) {
    beast::get_lowest_layer(ws_).async_connect(eps, [self = shared_from_this()](beast::error_code ec, const tcp::endpoint&) {
      if (ec) return self->fail("connect", ec);
      beast::get_lowest_layer(self->ws_).socket().set_option(tcp::no_delay(true));
      beast::get_lowest_layer(self->ws_).expires_never();
      self->ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::client));
      self->ws_.read_message_max(64u << 20);
      self->ws_.async_handshake(self->o_.host, "/ws", [self](beast::error_code e) {
        if (e) return self->fail("handshake", e);
        self->st_.connected = true;
        self->sub_ = "{\"type\":\"subscribe\",\"rate_hz\":" + std::to_string(self->o_.rate) +
                     ",\"every\":" + std::to_string(self->o_.every) + "}";
        self->ws_.async_write(asio::buffer(self->sub_), [self](beast::error_code e2, std::size_t) {
          if (e2) return self->fail("subscribe", e2);
          self->read();
        });
      });
    });
  }
  void close() {
    closing_ = true;
    beast::error_code ec;
    beast::get_lowest_layer(ws_).socket().close(ec);
  }

 private:
  void read() {
    ws_.async_read(buf_, [self = shared_from_this()](beast::error_code ec, std::size_t) { self->on_read(ec); });
  }
  void on_read(beast::error_code ec) {
    if (ec) {
      if (!closing_) {
        ++st_.disconnects;
        std::fprintf(stderr, "ws_latency: read: %s\n", ec.message().c_str());
      }
      return;
    }
    const double t = wall_now();
    const auto data = buf_.cdata();
    // The head comes before "samples" (the server appends the shared samples array last).
    std::string_view text(static_cast<const char*>(data.data()), std::min<std::size_t>(data.size(), 1024));
    if (text.find("\"type\":\"telemetry\"") != std::string_view::npos) {
      const double newest = field(text, "newest_sample_wall_s");
      if (t >= measure_from_) {
        ++st_.frames;
        if (!std::isnan(newest)) {
          st_.lat.push_back(t - newest);
          auto [it, fresh] = receipts_.try_emplace(newest, t, t);
          if (!fresh) it->second = {std::min(it->second.first, t), std::max(it->second.second, t)};
        }
      }
      st_.dropped = std::max(st_.dropped, field(text, "dropped"));
      st_.skipped = std::max(st_.skipped, field(text, "skipped_samples"));
    } else {
      ++st_.other;
    }
    buf_.consume(buf_.size());
    read();
  }
  void fail(const char* what, beast::error_code ec) {
    ++st_.disconnects;
    std::fprintf(stderr, "ws_latency: %s: %s\n", what, ec.message().c_str());
  }

  websocket::stream<beast::tcp_stream> ws_;
  const Options& o_;
  double measure_from_;
  Stats& st_;
  Receipts& receipts_;
  beast::flat_buffer buf_;
  std::string sub_;
  bool closing_ = false;
};

double pct(const std::vector<double>& sorted, double p) {
  if (sorted.empty()) return std::nan("");
  return sorted[std::min(sorted.size() - 1, static_cast<std::size_t>(p * static_cast<double>(sorted.size())))];
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  CLI::App app{"WebSocket latency load client for hydroarm-server /ws"};
  app.add_option("--host", o.host);
  app.add_option("--port", o.port)->required();
  app.add_option("--clients", o.clients)->check(CLI::Range(1, 1000));
  app.add_option("--rate", o.rate, "frames/s each client subscribes to")->check(CLI::Range(1.0, 200.0));
  app.add_option("--every", o.every, "every N-th sample")->check(CLI::Range(1, 1000));
  app.add_option("--seconds", o.seconds, "measurement window after the warm-up");
  app.add_option("--warmup", o.warmup, "seconds after connecting not counted");
  app.add_flag("--json", o.json, "print one JSON line instead of text");
  CLI11_PARSE(app, argc, argv);

  asio::io_context ioc{1};
  tcp::resolver resolver(ioc);
  const auto eps = resolver.resolve(o.host, std::to_string(o.port));
  const double t0 = wall_now();
  std::vector<Stats> stats(static_cast<std::size_t>(o.clients));
  std::vector<std::shared_ptr<Client>> clients;
  Receipts receipts;
  for (auto& st : stats) {
    clients.push_back(std::make_shared<Client>(ioc, o, t0 + o.warmup, st, receipts));
    clients.back()->start(eps);
  }
  rusage ru0{};
  getrusage(RUSAGE_SELF, &ru0);
  asio::steady_timer stop(ioc);
  stop.expires_after(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
      std::chrono::duration<double>(o.warmup + o.seconds)));
  stop.async_wait([&](beast::error_code) {
    for (auto& c : clients) c->close();
  });
  ioc.run();
  rusage ru1{};
  getrusage(RUSAGE_SELF, &ru1);
  auto secs = [](const timeval& a, const timeval& b) { return double(b.tv_sec - a.tv_sec) + 1e-6 * double(b.tv_usec - a.tv_usec); };
  const double cpu = secs(ru0.ru_utime, ru1.ru_utime) + secs(ru0.ru_stime, ru1.ru_stime);
  const double elapsed = wall_now() - t0;

  std::vector<double> all, minima, p99s;
  std::vector<long> frames;
  double dropped = 0, skipped = 0;
  int disconnects = 0, connected = 0;
  for (auto& st : stats) {
    all.insert(all.end(), st.lat.begin(), st.lat.end());
    std::sort(st.lat.begin(), st.lat.end());
    if (!st.lat.empty()) minima.push_back(st.lat.front()), p99s.push_back(pct(st.lat, 0.99));
    frames.push_back(st.frames);
    dropped = std::max(dropped, st.dropped);
    skipped = std::max(skipped, st.skipped);
    disconnects += st.disconnects;
    connected += st.connected;
  }
  std::sort(all.begin(), all.end());
  std::vector<double> first, spread;
  for (const auto& [newest, r] : receipts) first.push_back(r.first - newest), spread.push_back(r.second - r.first);
  std::sort(first.begin(), first.end());
  std::sort(spread.begin(), spread.end());
  std::sort(minima.begin(), minima.end());
  std::sort(p99s.begin(), p99s.end());
  std::sort(frames.begin(), frames.end());
  const double ms = 1e3;
  const double fmin = frames.empty() ? 0 : double(frames.front()), fmed = frames.empty() ? 0 : double(frames[frames.size() / 2]),
               fmax = frames.empty() ? 0 : double(frames.back());
  if (o.json) {
    std::printf(
        "{\"clients\":%d,\"connected\":%d,\"rate_hz\":%g,\"every\":%d,\"seconds\":%g,\"frames\":%zu,"
        "\"p50_ms\":%.3f,\"p99_ms\":%.3f,\"max_ms\":%.3f,\"frames_per_client_min\":%g,\"frames_per_client_median\":%g,"
        "\"frames_per_client_max\":%g,\"client_hz\":%.2f,\"dropped_max\":%g,\"skipped_max\":%g,\"disconnects\":%d,"
        "\"client_min_ms_min\":%.3f,\"client_min_ms_max\":%.3f,\"client_p99_ms_max\":%.3f,\"cpu_percent\":%.1f,"
        "\"first_p50_ms\":%.3f,\"first_p99_ms\":%.3f,\"spread_p50_ms\":%.3f,\"spread_p99_ms\":%.3f}\n",
        o.clients, connected, o.rate, o.every, o.seconds, all.size(), ms * pct(all, 0.5), ms * pct(all, 0.99),
        all.empty() ? std::nan("") : ms * all.back(), fmin, fmed, fmax, fmed / o.seconds, dropped, skipped, disconnects,
        minima.empty() ? std::nan("") : ms * minima.front(), minima.empty() ? std::nan("") : ms * minima.back(),
        p99s.empty() ? std::nan("") : ms * p99s.back(), 100.0 * cpu / elapsed, ms * pct(first, 0.5), ms * pct(first, 0.99),
        ms * pct(spread, 0.5), ms * pct(spread, 0.99));
  } else {
    std::printf("%d clients (%d connected) at %g Hz, every %d-th sample, %g s after %g s warm-up\n", o.clients, connected,
                o.rate, o.every, o.seconds, o.warmup);
    std::printf("latency sample->client: p50 %.2f ms, p99 %.2f ms, max %.2f ms (%zu frames)\n", ms * pct(all, 0.5),
                ms * pct(all, 0.99), all.empty() ? std::nan("") : ms * all.back(), all.size());
    std::printf("per-client minimum: %.2f..%.2f ms; per-client p99: %.2f..%.2f ms\n",
                minima.empty() ? std::nan("") : ms * minima.front(), minima.empty() ? std::nan("") : ms * minima.back(),
                p99s.empty() ? std::nan("") : ms * p99s.front(), p99s.empty() ? std::nan("") : ms * p99s.back());
    std::printf("frames per client: min %g, median %g, max %g (%.1f Hz); server dropped per client: max %g; "
                "skipped samples: max %g; disconnects %d\n",
                fmin, fmed, fmax, fmed / o.seconds, dropped, skipped, disconnects);
    std::printf("per frame (%zu): first client's latency p50 %.2f ms, p99 %.2f ms; last - first client p50 %.2f ms, p99 %.2f ms\n",
                first.size(), ms * pct(first, 0.5), ms * pct(first, 0.99), ms * pct(spread, 0.5), ms * pct(spread, 0.99));
    std::printf("this client's CPU: %.1f %% of a core\n", 100.0 * cpu / elapsed);
  }
  return connected == o.clients && disconnects == 0 ? 0 : 1;
}
