// A half-duplex RS-485 line in time: each character takes its wire time, frames keep the t3.5 silence and a driver turnaround.
#pragma once
#include <cstddef>
#include <cstdint>
#include <deque>
#include <vector>

namespace feeder::sim {

// What one frame costs on the wire besides its characters. The defaults are those of a 115200
// baud 8N1 line with MAX485-class transceivers:
// - 10 bits a character (start, 8 data, stop: the bridge opens its line 8N1);
// - the Modbus inter-frame silence t3.5 (Modbus over serial line V1.02, 2.5.1.1: 3.5 characters,
//   fixed at 1750 us above 19200 baud), kept before every frame whichever side talks: a slave
//   answers only after it (the firmware times it itself), and a master may not start before it;
// - turnaround_us before the first start bit of a frame from a driver that was off: the MAX485 /
//   SP485 driver enable (tZH, tZL) is 70 ns at most, and an auto-direction adapter (FTDI TXDEN)
//   raises DE one bit time ahead of the start bit, so about a bit time at 115200 (8.7 us): 10 us.
struct WireTiming {
    uint32_t baud = 115200;
    uint32_t bits_per_char = 10;
    uint32_t turnaround_us = 10;
    uint32_t interframe_us = 0;  // 0: t3.5 for the baud rate (see t35_us)

    uint32_t char_us() const;                // one character on the wire, rounded to the microsecond
    uint32_t t35_us() const;                 // the silence kept between frames
    static uint32_t t35_for(uint32_t baud);  // the spec's t3.5 for `baud` (11-bit characters below 19200)
};

// Bytes put on the line by the master (read from the pty) or by a unit (its reply) come out at
// the far end when their last stop bit has passed. One line, one talker at a time: a frame
// waits until the line is free, then t3.5 of silence, then the driver turnaround; bytes that
// continue a frame still on the wire follow it without a gap. Times are a wrapping microsecond
// clock (uint32_t), as the firmware's.
class PacedWire {
public:
    explicit PacedWire(WireTiming t);
    enum class From { kMaster, kUnit };
    void put(From from, const uint8_t* data, std::size_t n, uint32_t now_us);
    // Bytes from the master whose wire time has passed, each with the instant its last stop bit
    // reached the units (what the UART would timestamp).
    struct Arrived {
        uint8_t byte;
        uint32_t at_us;
    };
    std::vector<Arrived> take_for_units(uint32_t now_us);
    // Bytes from the units, in order, for the master side of the pty: whole frames whose last
    // stop bit has passed. The master acts on whole frames only, and a frame written in pieces
    // would meet its inter-byte timeout whenever this process is descheduled mid-frame (a USB
    // adapter's latency timer batches the same way).
    std::vector<uint8_t> take_for_master(uint32_t now_us);
    bool idle() const { return to_units_.empty() && to_master_.empty(); }
    // When something next falls due: the next byte for the units, or the end of the next frame
    // for the master. Only when !idle().
    uint32_t next_due_us() const;
    // The instant the last character put on the wire ends (the line is free from then on).
    uint32_t free_at_us() const { return free_us_; }
    const WireTiming& timing() const { return t_; }

private:
    struct Char {
        uint8_t byte;
        uint32_t due_us;
        bool ends_frame;  // the last character of one put()
    };
    WireTiming t_;
    uint32_t char_us_;
    uint32_t t35_us_;
    bool used_ = false;  // the line has carried a frame (before that, no silence to wait for)
    From last_from_ = From::kMaster;
    uint32_t free_us_ = 0;
    std::deque<Char> to_units_, to_master_;
};

}  // namespace feeder::sim
