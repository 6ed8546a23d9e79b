// Exit codes and the rendering of problem+json (RFC 9457) and other failed answers.
#include "feeder/ctl/problem.hpp"

#include <algorithm>
#include <cctype>

#include <nlohmann/json.hpp>

#include "feeder/ctl/table.hpp"

namespace feeder::ctl {

int exit_code_for_status(int status) {
    if (status >= 200 && status < 300) return kExitOk;
    if (status >= 400 && status < 500) return kExitClient;
    return kExitServer;
}

const char* reason_phrase(int status) {
    switch (status) {
        case 301: return "Moved Permanently";
        case 302: return "Found";
        case 307: return "Temporary Redirect";
        case 308: return "Permanent Redirect";
        case 400: return "Bad Request";
        case 401: return "Unauthorized";
        case 403: return "Forbidden";
        case 404: return "Not Found";
        case 405: return "Method Not Allowed";
        case 406: return "Not Acceptable";
        case 409: return "Conflict";
        case 413: return "Content Too Large";
        case 415: return "Unsupported Media Type";
        case 422: return "Unprocessable Content";
        case 429: return "Too Many Requests";
        case 500: return "Internal Server Error";
        case 502: return "Bad Gateway";
        case 503: return "Service Unavailable";
        case 504: return "Gateway Timeout";
        default: return "";
    }
}

namespace {

std::string media_type(const std::string& content_type) {
    std::string t = content_type.substr(0, content_type.find(';'));
    t.erase(std::remove_if(t.begin(), t.end(), [](unsigned char c) { return std::isspace(c); }), t.end());
    std::transform(t.begin(), t.end(), t.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    return t;
}

std::string str(const nlohmann::json& j, const char* key) {
    const auto it = j.find(key);
    return it != j.end() && it->is_string() ? sanitize(it->get<std::string>()) : std::string();
}

std::string http_line(int status) {
    std::string s = "HTTP " + std::to_string(status);
    if (*reason_phrase(status)) s += std::string(" ") + reason_phrase(status);
    return s;
}

// 429: when the gateway will take requests again, for the operator or the script's back-off.
std::string retry_after(const HttpResult& r) {
    const std::string after = sanitize(header_value(r.headers, "Retry-After"));
    return r.status == 429 && !after.empty() ? "  retry after " + after + " s\n" : std::string();
}

}  // namespace

std::string render_problem(const HttpResult& r) {
    const std::string type = media_type(r.content_type);
    nlohmann::json doc;
    if (type == "application/problem+json" || type == "application/json")
        doc = nlohmann::json::parse(r.body, nullptr, /*allow_exceptions=*/false);

    // A plain JSON body with a title or detail is a problem document sent with the wrong type.
    if (doc.is_object() && (doc.contains("title") || doc.contains("detail"))) {
        std::string title = str(doc, "title");
        const std::string detail = str(doc, "detail");
        if (title.empty()) title = http_line(r.status);
        std::string out = "feederctl: " + title;
        if (!detail.empty() && detail != title) out += ": " + detail;
        out += '\n';
        if (const auto it = doc.find("errors"); it != doc.end() && it->is_array()) {
            for (const auto& e : *it) {
                if (!e.is_object()) continue;
                // A body field has a pointer; a query or path parameter has its name instead.
                std::string where = str(e, "pointer");
                if (where.empty() && !str(e, "parameter").empty()) where = "parameter " + str(e, "parameter");
                const std::string d = str(e, "detail");
                if (where.empty() && (d.empty() || d == detail)) continue;  // says nothing the first line did not
                out += "  " + (where.empty() ? d : d.empty() ? where : where + ": " + d) + '\n';
            }
        }
        return out + retry_after(r);
    }

    std::string out = "feederctl: " + http_line(r.status);
    if (r.status >= 300 && r.status < 400) {
        const std::string location = sanitize(header_value(r.headers, "Location"));
        out += ": redirected";
        if (!location.empty()) out += " to " + location;
        out +=
            "; feederctl does not follow redirects (plain http to the gateway, TLS belongs to a reverse proxy)"
            " — give the gateway's own address with --url";
        return out + '\n';
    }
    // A proxy's HTML error page has nothing useful on its first line.
    if (type != "text/html" && !r.body.empty()) {
        std::string first = r.body.substr(0, r.body.find('\n'));
        if (first.size() > 200) first = first.substr(0, 200) + "...";
        first = sanitize(first);
        while (!first.empty() && first.back() == ' ') first.pop_back();
        if (!first.empty()) out += ": " + first;
    }
    return out + '\n' + retry_after(r);
}

}  // namespace feeder::ctl
