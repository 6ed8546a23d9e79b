// Token-bucket rate limiter keyed by principal (or remote address), thread-safe, with injectable time.
#pragma once

#include <chrono>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>

namespace feeder::api {

class RateLimiter {
public:
    using Clock = std::chrono::steady_clock;

    // rate_per_s <= 0 disables limiting. A key starts with a full bucket of `burst` tokens.
    RateLimiter(double rate_per_s, double burst) : rate_(rate_per_s), burst_(burst < 1 ? 1 : burst) {}

    // Takes one token for `key`: nullopt when allowed, else the seconds until a token is back.
    std::optional<double> take(const std::string& key, Clock::time_point now);

    std::size_t keys() const;

private:
    struct Bucket {
        double tokens;
        Clock::time_point at;
    };
    void prune(Clock::time_point now);

    double rate_, burst_;
    mutable std::mutex mu_;
    std::unordered_map<std::string, Bucket> buckets_;
    std::size_t calls_since_prune_ = 0;
};

}  // namespace feeder::api
