// The API's own Prometheus metrics: request counts, latency histogram per route, WebSocket clients.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <map>
#include <mutex>
#include <string>
#include <tuple>

namespace feeder::api {

class Metrics {
public:
    // Upper bounds of the latency buckets in seconds (+Inf is implied).
    static constexpr std::array<double, 12> kBuckets{0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
                                                     0.1,   0.25,   0.5,   1.0,  2.5,   5.0};

    // `route` is the route template ("/api/v1/doses/{id}"), never the raw path, and `method` is reduced to
    // method_label(): every label value comes from a closed set, whatever an anonymous client sends.
    void observe(const std::string& route, const std::string& method, int status, double seconds);
    void ws_clients_add(int delta) { ws_clients_ += delta; }
    long ws_clients() const { return ws_clients_; }
    std::uint64_t requests(const std::string& route, const std::string& method, int status) const;
    // The method as a label: GET, HEAD, POST, PUT, PATCH, DELETE, OPTIONS as they are, anything else "other".
    static const char* method_label(const std::string& method);

    // Prometheus text exposition format 0.0.4 of everything above.
    std::string text() const;

private:
    struct Histogram {
        std::array<std::uint64_t, kBuckets.size()> counts{};  // non-cumulative; summed on output
        std::uint64_t count = 0;
        double sum = 0;
    };
    mutable std::mutex mu_;
    std::map<std::tuple<std::string, std::string, int>, std::uint64_t> requests_;
    std::map<std::string, Histogram> latency_;
    std::atomic<long> ws_clients_{0};
};

}  // namespace feeder::api
