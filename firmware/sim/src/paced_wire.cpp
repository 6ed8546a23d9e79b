// PacedWire: character times, inter-frame silence and driver turnaround of a half-duplex RS-485 line.
#include "feeder/sim/paced_wire.hpp"

#include <algorithm>
#include <cmath>

namespace feeder::sim {

namespace {
// a - b on the wrapping microsecond clock
int32_t diff_us(uint32_t a, uint32_t b) { return static_cast<int32_t>(a - b); }
uint32_t later(uint32_t a, uint32_t b) { return diff_us(a, b) >= 0 ? a : b; }
}  // namespace

uint32_t WireTiming::char_us() const {
    return static_cast<uint32_t>(std::lround(1e6 * static_cast<double>(bits_per_char) / static_cast<double>(baud)));
}

uint32_t WireTiming::t35_for(uint32_t baud) {
    // the firmware's own rule (firmware/core/src/modbus_rtu.cpp): fixed above 19200 baud
    if (baud > 19200) return 1750;
    return static_cast<uint32_t>(std::lround(3.5 * 11e6 / static_cast<double>(baud)));
}

uint32_t WireTiming::t35_us() const { return interframe_us != 0 ? interframe_us : t35_for(baud); }

PacedWire::PacedWire(WireTiming t) : t_(t), char_us_(t.char_us()), t35_us_(t.t35_us()) {}

void PacedWire::put(From from, const uint8_t* data, std::size_t n, uint32_t now_us) {
    if (n == 0) return;
    uint32_t start = now_us;
    const bool on_wire = used_ && diff_us(free_us_, now_us) > 0;
    if (on_wire && from == last_from_) {
        start = free_us_;  // the same talker's frame still going out: its next characters follow
    } else if (used_) {
        // a new frame: the line must have been silent t3.5, then the talker's driver comes on
        start = later(now_us, free_us_ + t35_us_) + t_.turnaround_us;
    } else {
        start = now_us + t_.turnaround_us;
    }
    auto& q = from == From::kMaster ? to_units_ : to_master_;
    uint32_t end = start;
    for (std::size_t i = 0; i < n; ++i) {
        end += char_us_;
        q.push_back({data[i], end, i + 1 == n});
    }
    used_ = true;
    last_from_ = from;
    free_us_ = end;
}

std::vector<PacedWire::Arrived> PacedWire::take_for_units(uint32_t now_us) {
    std::vector<Arrived> out;
    while (!to_units_.empty() && diff_us(now_us, to_units_.front().due_us) >= 0) {
        out.push_back({to_units_.front().byte, to_units_.front().due_us});
        to_units_.pop_front();
    }
    return out;
}

std::vector<uint8_t> PacedWire::take_for_master(uint32_t now_us) {
    std::vector<uint8_t> out;
    // whole frames only: up to the last frame end that has passed
    std::size_t upto = 0;
    for (std::size_t i = 0; i < to_master_.size() && diff_us(now_us, to_master_[i].due_us) >= 0; ++i)
        if (to_master_[i].ends_frame) upto = i + 1;
    for (std::size_t i = 0; i < upto; ++i) out.push_back(to_master_[i].byte);
    to_master_.erase(to_master_.begin(), to_master_.begin() + static_cast<std::ptrdiff_t>(upto));
    return out;
}

uint32_t PacedWire::next_due_us() const {
    bool have = false;
    uint32_t due = 0;
    if (!to_units_.empty()) {
        due = to_units_.front().due_us;
        have = true;
    }
    for (const Char& c : to_master_) {
        if (!c.ends_frame) continue;
        due = have && diff_us(due, c.due_us) <= 0 ? due : c.due_us;
        break;
    }
    return due;
}

}  // namespace feeder::sim
