// HX711 read protocol: data ready, 24 bits MSB first on SCK, 1..3 extra pulses for the gain.
#include "feeder/board/hx711.hpp"

namespace feeder::board {

Hx711Status hx711_read(Hx711Pins& pins, Hx711Gain next_gain, int32_t* counts, const Hx711Timing& t) {
    pins.set_sck(false);
    uint32_t waited_us = 0;
    while (pins.read_dout()) {
        if (waited_us >= t.timeout_us) return Hx711Status::kNotReady;
        pins.delay_us(t.poll_us);
        waited_us += t.poll_us;
    }
    uint32_t raw = 0;
    const uint32_t pulses = static_cast<uint32_t>(next_gain);
    for (uint32_t i = 0; i < pulses; ++i) {
        pins.set_sck(true);
        pins.delay_us(t.sck_high_us);  // DOUT settles 0.1 us after the rising edge
        if (i < 24) raw = (raw << 1) | (pins.read_dout() ? 1u : 0u);
        pins.set_sck(false);
        pins.delay_us(t.sck_low_us);
    }
    *counts = hx711_sign_extend(raw);
    return Hx711Status::kOk;
}

void hx711_power_down(Hx711Pins& pins) {
    pins.set_sck(false);
    pins.set_sck(true);
    pins.delay_us(kHx711PowerDownUs + 4);
}

void hx711_power_up(Hx711Pins& pins) { pins.set_sck(false); }

}  // namespace feeder::board
