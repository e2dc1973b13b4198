// Static files under the web root (the dashboard): every path outside /api, GET and HEAD.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "server/service.hpp"

namespace hydroarm::server {

namespace fs = std::filesystem;

HttpResponse Service::static_file(const std::string& path) {
  // Decoded path; reject anything that could climb out of the web root.
  if (path.find("..") != std::string::npos || path.find('\0') != std::string::npos || path.find('\\') != std::string::npos)
    return problem(404, "", "no file " + path);
  fs::path root = fs::weakly_canonical(cfg_.web_root);
  if (root.filename().empty()) root = root.parent_path();  // "web/" names the folder "web"
  // Relative to the root: "//abs/path" must not become the absolute path /abs/path.
  const std::string rel = path.substr(std::min(path.find_first_not_of('/'), path.size()));
  fs::path p = root / fs::path(rel.empty() ? "index.html" : rel);
  std::error_code ec;
  if (fs::is_directory(p, ec)) p /= "index.html";
  const fs::path canon = fs::weakly_canonical(p, ec);
  // Inside the root by whole path components ("/srv/web-old" is not inside "/srv/web").
  const bool inside = !ec && std::mismatch(root.begin(), root.end(), canon.begin(), canon.end()).first == root.end();
  if (!inside || !fs::is_regular_file(canon, ec)) return problem(404, "", "no file " + path);
  std::ifstream f(canon, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  HttpResponse r;
  r.body = ss.str();
  const std::string ext = canon.extension().string();
  r.content_type = ext == ".html" ? "text/html; charset=utf-8"
                   : ext == ".js" ? "text/javascript; charset=utf-8"
                   : ext == ".css" ? "text/css; charset=utf-8"
                   : ext == ".json" ? "application/json"
                   : ext == ".svg" ? "image/svg+xml"
                   : ext == ".png" ? "image/png"
                                   : "application/octet-stream";
  return r;
}

}  // namespace hydroarm::server
