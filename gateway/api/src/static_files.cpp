// Static files of the dashboard: path checks first (decoded segments, then the canonical path), then the file.
#include "feeder/api/static_files.hpp"

#include <fstream>
#include <sstream>
#include <system_error>

#include "feeder/api/api.hpp"

namespace fs = std::filesystem;

namespace feeder::api {
namespace {

std::optional<std::string> read_file(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    if (!in) return std::nullopt;
    std::ostringstream os;
    os << in.rdbuf();
    return os.str();
}

bool inside(const fs::path& root, const fs::path& p) {
    auto r = root.begin(), q = p.begin();
    for (; r != root.end(); ++r, ++q)
        if (q == p.end() || *r != *q) return false;
    return true;
}

}  // namespace

StaticFiles::StaticFiles(const fs::path& root) {
    std::error_code ec;
    if (!root.empty()) root_ = fs::canonical(root, ec);
    if (ec) root_.clear();
}

const char* StaticFiles::mime_type(const std::string& ext) {
    static const std::pair<const char*, const char*> kTypes[] = {
        {".html", "text/html; charset=utf-8"},
        {".htm", "text/html; charset=utf-8"},
        {".js", "text/javascript; charset=utf-8"},
        {".mjs", "text/javascript; charset=utf-8"},
        {".css", "text/css; charset=utf-8"},
        {".json", "application/json"},
        {".map", "application/json"},
        {".svg", "image/svg+xml"},
        {".png", "image/png"},
        {".jpg", "image/jpeg"},
        {".jpeg", "image/jpeg"},
        {".gif", "image/gif"},
        {".webp", "image/webp"},
        {".ico", "image/vnd.microsoft.icon"},
        {".woff", "font/woff"},
        {".woff2", "font/woff2"},
        {".ttf", "font/ttf"},
        {".txt", "text/plain; charset=utf-8"},
        {".webmanifest", "application/manifest+json"},
        {".wasm", "application/wasm"},
    };
    std::string e;
    for (char c : ext) e += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    for (const auto& [k, v] : kTypes)
        if (e == k) return v;
    return "application/octet-stream";
}

Response StaticFiles::serve(const Request& req) const {
    if (req.method != "GET") {
        Response r = Api::problem(405, "Method not allowed", "static files are read with GET", req.path);
        r.headers.emplace("Allow", "GET");
        return r;
    }
    auto refuse = [&](const std::string& why) { return Api::problem(400, "Invalid request", why, req.path); };
    auto missing = [&] { return Api::problem(404, "Not found", "no such file: " + req.path, req.path); };

    // Decode each raw segment on its own so "%2e%2e" and "%2F" are judged after decoding.
    std::vector<std::string> segs;
    std::size_t start = 1;
    while (start <= req.path.size()) {
        std::size_t end = req.path.find('/', start);
        if (end == std::string::npos) end = req.path.size();
        auto seg = percent_decode(req.path.substr(start, end - start));
        if (!seg) return refuse("malformed percent-encoding in the path");
        for (char c : *seg)
            if (c == '\0' || c == '\\' || c == '/') return refuse("the path has a forbidden character");
        if (*seg == "..") return refuse("the path leaves the web root");
        if (!seg->empty() && *seg != ".") segs.push_back(*seg);
        start = end + 1;
    }
    if (req.path.empty() || req.path[0] != '/') return refuse("the path must start with /");
    if (root_.empty()) return missing();
    for (const auto& s : segs)
        if (s[0] == '.') return missing();  // dotfiles (.env, .git) are never served

    fs::path p = root_;
    for (const auto& s : segs) p /= s;
    std::error_code ec;
    if (fs::is_directory(p, ec)) p /= "index.html";
    bool found = fs::is_regular_file(p, ec);
    if (!found && (segs.empty() || segs.back().find('.') == std::string::npos)) {
        p = root_ / "index.html";  // a dashboard route such as /ponds/p1
        found = fs::is_regular_file(p, ec);
    }
    if (!found) return missing();
    // A symlink inside the root may point outside it.
    const fs::path real = fs::canonical(p, ec);
    if (ec || !inside(root_, real)) return refuse("the path leaves the web root");
    auto body = read_file(real);
    if (!body) return missing();

    Response r;
    r.status = 200;
    r.content_type = mime_type(real.extension().string());
    // index.html names hashed assets: always revalidate it, cache the rest for an hour.
    r.headers.emplace("Cache-Control", real.filename() == "index.html" ? "no-cache" : "public, max-age=3600");
    r.headers.emplace("X-Content-Type-Options", "nosniff");
    r.body = std::move(*body);
    return r;
}

}  // namespace feeder::api
