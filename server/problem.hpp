#pragma once
// Answers and request parts shared by the service's handlers: problem details (RFC 9457),
// JSON responses written with invalid UTF-8 replaced, the request body as a JSON object, query
// strings and their integers.

#include <map>
#include <string>

#include <nlohmann/json.hpp>

#include "server/http_types.hpp"

namespace hydroarm::server {

using Query = std::map<std::string, std::string>;

// Problem details (RFC 9457) as a response; an empty title is the status's reason phrase. `extra`:
// members of the problem besides these (e.g. "errors", every field error of a PATCH).
HttpResponse problem(int status, const std::string& title, const std::string& detail, const std::string& field = "",
                     const nlohmann::json& extra = nullptr);

// Request bytes (paths, queries, headers) reach messages as they came; invalid UTF-8 is
// written as U+FFFD instead of making dump() throw.
std::string dump_safe(const nlohmann::json& j);
HttpResponse json_response(int status, const nlohmann::json& j);

// ASCII lower case (header values, schemes).
std::string lower(std::string s);

// "source: field 'a.b[1]' ..." -> "a.b[1]" (empty if the message names no field).
std::string field_of(const std::string& msg);

// %XX decoded, '+' as a space; a '%' not followed by two hex digits stays as it is.
std::string url_decode(const std::string& s);
// "a=1&b=x%20y" -> {a: "1", b: "x y"}; a key without '=' has the empty value.
Query parse_query(const std::string& q);

// Parses a request body as a JSON object: 400 if malformed, 422 if not an object (an empty
// body is {} when allow_empty).
bool parse_body(const std::string& body, nlohmann::json& out, HttpResponse& err, bool allow_empty);

// A query integer in [lo, hi], else a 422 naming the key; `out` unchanged when absent.
bool query_int(const Query& q, const char* key, int lo, int hi, int& out, HttpResponse& err);

}  // namespace hydroarm::server
