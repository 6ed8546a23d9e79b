// Token buckets per key; idle full buckets are forgotten so anonymous addresses cannot grow the map forever.
#include "feeder/api/rate_limit.hpp"

#include <algorithm>

namespace feeder::api {

std::optional<double> RateLimiter::take(const std::string& key, Clock::time_point now) {
    if (rate_ <= 0) return std::nullopt;
    std::lock_guard<std::mutex> lock(mu_);
    if (++calls_since_prune_ >= 1024) prune(now);
    auto [it, fresh] = buckets_.try_emplace(key, Bucket{burst_, now});
    Bucket& b = it->second;
    if (!fresh && now > b.at) {
        const double elapsed = std::chrono::duration<double>(now - b.at).count();
        b.tokens = std::min(burst_, b.tokens + elapsed * rate_);
        b.at = now;
    }
    if (b.tokens >= 1.0) {
        b.tokens -= 1.0;
        return std::nullopt;
    }
    return (1.0 - b.tokens) / rate_;
}

std::size_t RateLimiter::keys() const {
    std::lock_guard<std::mutex> lock(mu_);
    return buckets_.size();
}

void RateLimiter::prune(Clock::time_point now) {
    calls_since_prune_ = 0;
    // A bucket that would have refilled by now is the same as no bucket.
    const double refill_s = burst_ / rate_;
    for (auto it = buckets_.begin(); it != buckets_.end();) {
        if (std::chrono::duration<double>(now - it->second.at).count() >= refill_s)
            it = buckets_.erase(it);
        else
            ++it;
    }
}

}  // namespace feeder::api
