// Plain request/response helpers: header lookup, target splitting, percent coding, reason phrases.
#include "feeder/api/http.hpp"

#include <cctype>

namespace feeder::api {

bool CaseInsensitiveLess::operator()(const std::string& a, const std::string& b) const {
    const std::size_t n = std::min(a.size(), b.size());
    for (std::size_t i = 0; i < n; ++i) {
        const int ca = std::tolower(static_cast<unsigned char>(a[i]));
        const int cb = std::tolower(static_cast<unsigned char>(b[i]));
        if (ca != cb) return ca < cb;
    }
    return a.size() < b.size();
}

namespace {
std::string first(const Headers& h, const std::string& name) {
    auto it = h.find(name);
    return it == h.end() ? std::string() : it->second;
}
int hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}
}  // namespace

std::string Request::header(const std::string& name) const { return first(headers, name); }
std::string Response::header(const std::string& name) const { return first(headers, name); }

Request Request::make(std::string method, std::string target, std::string body, Headers headers,
                      std::string remote_addr) {
    Request r;
    r.method = std::move(method);
    r.target = std::move(target);
    const auto q = r.target.find('?');
    r.path = r.target.substr(0, q);
    if (q != std::string::npos) r.query = parse_query(r.target.substr(q + 1));
    r.headers = std::move(headers);
    r.body = std::move(body);
    r.remote_addr = std::move(remote_addr);
    return r;
}

std::optional<std::string> percent_decode(const std::string& s, bool plus_is_space) {
    std::string out;
    out.reserve(s.size());
    for (std::size_t i = 0; i < s.size(); ++i) {
        const char c = s[i];
        if (c == '%') {
            if (i + 2 >= s.size()) return std::nullopt;
            const int hi = hex_value(s[i + 1]), lo = hex_value(s[i + 2]);
            if (hi < 0 || lo < 0) return std::nullopt;
            out += static_cast<char>(hi * 16 + lo);
            i += 2;
        } else if (c == '+' && plus_is_space) {
            out += ' ';
        } else {
            out += c;
        }
    }
    return out;
}

std::string percent_encode(const std::string& s) {
    static const char* kHex = "0123456789ABCDEF";
    std::string out;
    for (unsigned char c : s) {
        if (std::isalnum(c) || c == '-' || c == '.' || c == '_' || c == '~') {
            out += static_cast<char>(c);
        } else {
            out += '%';
            out += kHex[c >> 4];
            out += kHex[c & 15];
        }
    }
    return out;
}

Query parse_query(const std::string& query) {
    Query out;
    std::size_t start = 0;
    while (start <= query.size()) {
        std::size_t end = query.find('&', start);
        if (end == std::string::npos) end = query.size();
        const std::string part = query.substr(start, end - start);
        if (!part.empty()) {
            const auto eq = part.find('=');
            const std::string k = part.substr(0, eq);
            const std::string v = eq == std::string::npos ? std::string() : part.substr(eq + 1);
            out.emplace(percent_decode(k, true).value_or(k), percent_decode(v, true).value_or(v));
        }
        start = end + 1;
    }
    return out;
}

const char* reason_phrase(int status) {
    switch (status) {
        case 101: return "Switching Protocols";
        case 200: return "OK";
        case 201: return "Created";
        case 204: return "No Content";
        case 304: return "Not Modified";
        case 400: return "Bad Request";
        case 401: return "Unauthorized";
        case 403: return "Forbidden";
        case 404: return "Not Found";
        case 405: return "Method Not Allowed";
        case 409: return "Conflict";
        case 413: return "Content Too Large";
        case 415: return "Unsupported Media Type";
        case 422: return "Unprocessable Content";
        case 426: return "Upgrade Required";
        case 429: return "Too Many Requests";
        case 500: return "Internal Server Error";
        case 503: return "Service Unavailable";
        default: return status < 300 ? "OK" : status < 500 ? "Client Error" : "Server Error";
    }
}

bool etag_matches(const std::string& if_none_match, const std::string& etag) {
    std::size_t at = 0;
    while (at < if_none_match.size()) {
        std::size_t end = if_none_match.find(',', at);
        if (end == std::string::npos) end = if_none_match.size();
        std::string tag = if_none_match.substr(at, end - at);
        const auto b = tag.find_first_not_of(" \t"), e = tag.find_last_not_of(" \t");
        tag = b == std::string::npos ? std::string() : tag.substr(b, e - b + 1);
        if (tag == "*") return true;
        if (tag.rfind("W/", 0) == 0) tag.erase(0, 2);  // If-None-Match compares weakly (RFC 9110 13.1.2)
        if (!tag.empty() && tag == etag) return true;
        at = end + 1;
    }
    return false;
}

}  // namespace feeder::api
