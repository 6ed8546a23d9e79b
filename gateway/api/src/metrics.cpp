// Prometheus counters and histograms of the HTTP layer, rendered in the text exposition format.
#include "feeder/api/metrics.hpp"

#include <sstream>

namespace feeder::api {
namespace {

// Label values escape backslash, quote and newline (exposition format 0.0.4).
std::string label(const std::string& v) {
    std::string out;
    for (char c : v) {
        if (c == '\\')
            out += "\\\\";
        else if (c == '"')
            out += "\\\"";
        else if (c == '\n')
            out += "\\n";
        else
            out += c;
    }
    return out;
}

std::string fmt(double d) {
    std::ostringstream os;
    os.imbue(std::locale::classic());
    os << d;
    return os.str();
}

}  // namespace

const char* Metrics::method_label(const std::string& method) {
    // Methods are case-sensitive (RFC 9110): "get" is not GET, and is "other" like any invented one.
    static constexpr const char* kKnown[] = {"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"};
    for (const char* m : kKnown)
        if (method == m) return m;
    return "other";
}

void Metrics::observe(const std::string& route, const std::string& method, int status, double seconds) {
    std::lock_guard<std::mutex> lock(mu_);
    ++requests_[{route, method_label(method), status}];
    Histogram& h = latency_[route];
    ++h.count;
    h.sum += seconds;
    for (std::size_t i = 0; i < kBuckets.size(); ++i)
        if (seconds <= kBuckets[i]) {
            ++h.counts[i];
            break;
        }
}

std::uint64_t Metrics::requests(const std::string& route, const std::string& method, int status) const {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = requests_.find({route, method_label(method), status});
    return it == requests_.end() ? 0 : it->second;
}

std::string Metrics::text() const {
    std::ostringstream os;
    os.imbue(std::locale::classic());
    std::lock_guard<std::mutex> lock(mu_);
    os << "# HELP feeder_http_requests_total HTTP requests answered, by route template, method and status.\n"
          "# TYPE feeder_http_requests_total counter\n";
    for (const auto& [key, n] : requests_)
        os << "feeder_http_requests_total{route=\"" << label(std::get<0>(key)) << "\",method=\""
           << label(std::get<1>(key)) << "\",status=\"" << std::get<2>(key) << "\"} " << n << "\n";
    os << "# HELP feeder_http_request_duration_seconds Time to answer an HTTP request, by route template.\n"
          "# TYPE feeder_http_request_duration_seconds histogram\n";
    for (const auto& [route, h] : latency_) {
        std::uint64_t cumulative = 0;
        for (std::size_t i = 0; i < kBuckets.size(); ++i) {
            cumulative += h.counts[i];
            os << "feeder_http_request_duration_seconds_bucket{route=\"" << label(route) << "\",le=\""
               << fmt(kBuckets[i]) << "\"} " << cumulative << "\n";
        }
        os << "feeder_http_request_duration_seconds_bucket{route=\"" << label(route) << "\",le=\"+Inf\"} " << h.count
           << "\n";
        os << "feeder_http_request_duration_seconds_sum{route=\"" << label(route) << "\"} " << fmt(h.sum) << "\n";
        os << "feeder_http_request_duration_seconds_count{route=\"" << label(route) << "\"} " << h.count << "\n";
    }
    os << "# HELP feeder_ws_clients WebSocket clients connected to /api/v1/stream.\n"
          "# TYPE feeder_ws_clients gauge\n"
       << "feeder_ws_clients " << ws_clients_.load() << "\n";
    return os.str();
}

}  // namespace feeder::api
