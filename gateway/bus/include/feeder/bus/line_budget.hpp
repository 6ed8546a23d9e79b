// What one RS-485 line can carry: time per live-state poll at a baud rate and the units it serves.
#pragma once
#include <cstdint>
#include <string>

namespace feeder::bus {

struct LineBudgetInput {
    int baud = 115200;
    int bits_per_char = 10;      // 8N1: start + 8 data + stop (8E1 / 8N2 would be 11)
    int words = 45;              // registers read per poll (live_state)
    double turnaround_ms = 1.0;  // unit's reply latency after the request's t3.5 (firmware + driver)
    double master_gap_ms = 0.5;  // gateway's latency before the next request (scheduling, USB)
    double rate_hz = 5.0;        // polls per second each unit needs
};

struct LineBudget {
    int request_bytes = 0;   // FC 0x04 request: addr, fc, start(2), count(2), crc(2) = 8
    int response_bytes = 0;  // addr, fc, byte count, 2N data, crc(2) = 5 + 2N
    int bytes_per_poll = 0;
    double char_us = 0;  // one character on the wire
    double gap_us = 0;   // t3.5: 3.5 characters, fixed at 1750 us above 19200 baud (Modbus serial line spec)
    double wire_ms = 0;  // characters of both frames
    double poll_ms = 0;  // wire + two t3.5 gaps + turnaround + master gap
    double polls_per_s = 0;
    int units_at_rate = 0;  // units served at rate_hz each
};

LineBudget compute_line_budget(const LineBudgetInput& in);
std::string to_json(const LineBudgetInput& in, const LineBudget& b);

}  // namespace feeder::bus
