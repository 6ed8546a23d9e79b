// The built dashboard under a web root: GET of non-/api paths, index.html fallback, MIME types, no traversal.
#pragma once

#include <filesystem>
#include <string>

#include "feeder/api/http.hpp"

namespace feeder::api {

class StaticFiles {
public:
    // An empty root serves nothing (every path is 404).
    explicit StaticFiles(const std::filesystem::path& root);

    // The file at the request path; "/" and directories give their index.html; an unknown path without
    // a dot in its last segment gives /index.html (client-side routes of the dashboard). Paths with ".."
    // segments (also percent-encoded), backslashes, NULs or that leave the root through a symlink are 400;
    // hidden files (".env") and anything else missing are 404; methods other than GET are 405.
    Response serve(const Request& req) const;

    static const char* mime_type(const std::string& extension);  // ".js" -> "text/javascript; charset=utf-8"

private:
    std::filesystem::path root_;  // canonical, or empty
};

}  // namespace feeder::api
