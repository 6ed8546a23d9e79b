// FarmClock: real time, a fast simulated day, or a manual clock for tests.
#include "feeder/service/farm_clock.hpp"

#include <chrono>

namespace feeder::service {

std::int64_t steady_ms() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now().time_since_epoch())
        .count();
}

TimeMs system_ms() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

FarmClock::FarmClock() = default;

FarmClock::FarmClock(TimeMs start_ms, double scale)
    : start_ms_(start_ms),
      steady_start_ns_(std::chrono::steady_clock::now().time_since_epoch().count()),
      scale_(scale),
      simulated_(true) {}

FarmClock FarmClock::manual(TimeMs start_ms) {
    FarmClock c;
    c.manual_ = std::make_shared<std::atomic<TimeMs>>(start_ms);
    c.scale_ = 60.0;  // behaves as a fast clock: unfinished doses are re-sent whatever their age
    return c;
}

TimeMs FarmClock::now_ms() const {
    if (manual_) return manual_->load();
    if (!simulated_) return system_ms();
    const auto elapsed_ns = std::chrono::steady_clock::now().time_since_epoch().count() - steady_start_ns_;
    return start_ms_ + static_cast<TimeMs>(static_cast<double>(elapsed_ns) / 1e6 * scale_);
}

}  // namespace feeder::service
