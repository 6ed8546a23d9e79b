// HX711 load-cell converter: the bit-banged read protocol over an abstract pin interface.
#pragma once
#include <stdint.h>

namespace feeder::board {

// What the register-level driver provides: SCK out, DOUT in, a busy-wait.
class Hx711Pins {
public:
    virtual void set_sck(bool high) = 0;
    virtual bool read_dout() = 0;
    virtual void delay_us(uint32_t us) = 0;

protected:
    ~Hx711Pins() = default;
};

// The pulse count after the 24 data bits selects the input and gain of the NEXT conversion.
enum class Hx711Gain : uint8_t { kA128 = 25, kB32 = 26, kA64 = 27 };

enum class Hx711Status : uint8_t { kOk = 0, kNotReady };

struct Hx711Timing {
    // SCK high must stay under 60 us or the chip powers down (and the conversion is lost), so
    // the caller masks interrupts around read(); 1 us clears the 0.2 us minimum of each phase.
    uint32_t sck_high_us = 1;
    uint32_t sck_low_us = 1;
    uint32_t poll_us = 50;         // between looks at DOUT while waiting for data ready
    uint32_t timeout_us = 120000;  // > one 10 SPS conversion (100 ms)
};

constexpr uint32_t kHx711PowerDownUs = 60;  // SCK high this long powers the chip down

// 24-bit two's complement from the raw bits, MSB first.
constexpr int32_t hx711_sign_extend(uint32_t raw24) {
    return static_cast<int32_t>((raw24 & 0x800000u) != 0 ? (raw24 | 0xFF000000u) : (raw24 & 0x00FFFFFFu));
}

// Waits for data ready (DOUT low), clocks out 24 bits and the gain pulses.
// kNotReady after timeout_us with no pulse sent: the chip is absent, powered down or busy.
Hx711Status hx711_read(Hx711Pins& pins, Hx711Gain next_gain, int32_t* counts, const Hx711Timing& t = {});
void hx711_power_down(Hx711Pins& pins);  // SCK held high > 60 us; power_up() releases it
void hx711_power_up(Hx711Pins& pins);

}  // namespace feeder::board
