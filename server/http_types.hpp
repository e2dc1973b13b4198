#pragma once
// The service's plain request and response (no sockets, no Beast): what the transport
// (http_codec.hpp, http_server.cpp) hands to Service::handle and writes back.

#include <functional>
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace hydroarm::server {

struct HttpRequest {
  std::string method;  // GET, POST, PATCH, DELETE, ...
  std::string target;  // path and query, as received
  std::string body;
  std::map<std::string, std::string> headers;  // lower-case names
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;
  // A body too large to build in memory (sample downloads): each call appends the next part
  // (~64 KiB) to its argument and returns whether more follow. Called on a handler thread, one
  // part at a time as the client takes them; the transport sends it chunked. Empty: `body`.
  std::function<bool(std::string&)> stream;
};

}  // namespace hydroarm::server
