// The farm's clock: real time, or a simulated day that runs faster (tests and the demo).
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>

#include "feeder/service/meal_calendar.hpp"

namespace feeder::service {

// Real time, or a simulated day that runs `scale` times faster from `start` (tests and the demo).
// Doses still take their physical time on the dispensers.
class FarmClock {
public:
    FarmClock();                               // real time
    FarmClock(TimeMs start_ms, double scale);  // simulated
    // A clock that moves only when told (tests); copies share the time.
    static FarmClock manual(TimeMs start_ms);
    void set_ms(TimeMs t) const {
        if (manual_) manual_->store(t);
    }
    TimeMs now_ms() const;
    double scale() const { return scale_; }

private:
    std::shared_ptr<std::atomic<TimeMs>> manual_;
    TimeMs start_ms_ = 0;
    std::int64_t steady_start_ns_ = 0;
    double scale_ = 1.0;
    bool simulated_ = false;
};

// Real (steady) time in ms, for the throttles and watchdogs that must not follow a fast farm clock.
std::int64_t steady_ms();
// The system clock in ms since the epoch.
TimeMs system_ms();

}  // namespace feeder::service
