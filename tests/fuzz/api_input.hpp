// The text form of an HTTP request in fuzz_api_http's corpus, shared by the fuzzer and the corpus replay on the core.
//
// "METHOD TARGET\n", header lines "Name: value\n" up to an empty line, then the body; a missing part is empty
// ("\r\n" works too). Plain text rather than raw HTTP: the server's Beast parser is not what is fuzzed, and seeds
// stay readable and editable by hand.
#pragma once

#include <string>

#include "feeder/api/http.hpp"

namespace feeder::api::fuzz {

// One line of `in` from `at`, without its "\n" (or "\r\n"); false at the end.
inline bool next_line(const std::string& in, std::size_t& at, std::string& line) {
    if (at >= in.size()) return false;
    std::size_t end = in.find('\n', at);
    if (end == std::string::npos) end = in.size();
    line = in.substr(at, end - at);
    if (!line.empty() && line.back() == '\r') line.pop_back();
    at = end + 1;
    return true;
}

inline Request parse_request(const std::string& in, const std::string& remote_addr = "10.0.0.1") {
    std::size_t at = 0;
    std::string line, method, target;
    if (next_line(in, at, line)) {
        const std::size_t sp = line.find(' ');
        method = line.substr(0, sp);
        target = sp == std::string::npos ? "" : line.substr(sp + 1);
    }
    Headers headers;
    while (next_line(in, at, line) && !line.empty()) {
        const std::size_t colon = line.find(':');
        std::string value = colon == std::string::npos ? "" : line.substr(colon + 1);
        if (!value.empty() && value.front() == ' ') value.erase(0, 1);
        headers.emplace(line.substr(0, colon), value);
    }
    const std::string body = at < in.size() ? in.substr(at) : "";
    return Request::make(method, target, body, headers, remote_addr);
}

}  // namespace feeder::api::fuzz
