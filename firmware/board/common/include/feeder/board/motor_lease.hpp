// The belt motor's dead-man: a drive command holds the motor for two tick-timer periods; the timer interrupt cuts it after that.
#pragma once
#include <stdint.h>

namespace feeder::board {

// The main loop renews the lease each time it drives (once per control tick); the tick timer's
// interrupt, which runs whether or not the loop does, spends it. A loop that stops driving
// therefore loses the motor at the second timer period without a drive: between one and two
// control ticks after it stopped, well before the 0.5 s independent watchdog (0.33 s at the
// LSI's fastest) resets the chip. Two periods, not one, because the loop drives a little after
// each timer edge (it wakes on that edge), so one period would cut a healthy loop that was
// merely late. What it cannot cover: a hang with interrupts masked, or inside an interrupt of
// higher priority than the tick's; that is left to the watchdog.
//
// Concurrency: renew() runs in the main loop, spend() in the tick interrupt, which cannot be
// preempted by the loop; a byte store is atomic on Cortex-M3, so the worst interleaving is a
// renewal landing right after a spend, which only extends the lease to its full length.
class MotorLease {
public:
    static constexpr uint8_t kTicks = 2;

    // Main loop: before the new output is written, so an interrupt between the two finds a
    // live lease and cannot cut the command that is being set.
    void renew() { left_ticks_ = kTicks; }

    // Tick interrupt: one period gone. True when the lease has run out: the caller cuts the
    // motor (again, harmlessly, on every later period until the loop drives again).
    bool spend() {
        const uint8_t left = left_ticks_;
        if (left > 0) left_ticks_ = static_cast<uint8_t>(left - 1);
        return left <= 1;
    }

private:
    volatile uint8_t left_ticks_ = 0;  // 0 at reset: no lease until the first drive
};

}  // namespace feeder::board
