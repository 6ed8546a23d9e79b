// Line budget arithmetic: bytes, character times and inter-frame gaps of one Modbus RTU poll.
#include "feeder/bus/line_budget.hpp"

#include <cmath>

#include <nlohmann/json.hpp>

namespace feeder::bus {

LineBudget compute_line_budget(const LineBudgetInput& in) {
    LineBudget b;
    b.request_bytes = 8;
    b.response_bytes = 5 + 2 * in.words;
    b.bytes_per_poll = b.request_bytes + b.response_bytes;
    b.char_us = 1e6 * in.bits_per_char / in.baud;
    // above 19200 baud the spec fixes t3.5 at 1.75 ms instead of scaling it with the baud rate
    b.gap_us = in.baud > 19200 ? 1750.0 : 3.5 * b.char_us;
    b.wire_ms = b.bytes_per_poll * b.char_us / 1000.0;
    b.poll_ms = b.wire_ms + 2 * b.gap_us / 1000.0 + in.turnaround_ms + in.master_gap_ms;
    b.polls_per_s = 1000.0 / b.poll_ms;
    b.units_at_rate = static_cast<int>(std::floor(b.polls_per_s / in.rate_hz));
    return b;
}

std::string to_json(const LineBudgetInput& in, const LineBudget& b) {
    nlohmann::json j = {{"baud", in.baud},
                        {"words", in.words},
                        {"bytes_per_poll", b.bytes_per_poll},
                        {"request_bytes", b.request_bytes},
                        {"response_bytes", b.response_bytes},
                        {"char_us", b.char_us},
                        {"t35_us", b.gap_us},
                        {"turnaround_ms", in.turnaround_ms},
                        {"master_gap_ms", in.master_gap_ms},
                        {"poll_ms", b.poll_ms},
                        {"computed_polls_per_s", b.polls_per_s},
                        {"rate_hz", in.rate_hz},
                        {"units_at_rate", b.units_at_rate}};
    return j.dump();
}

}  // namespace feeder::bus
