// The processor-in-the-loop link between the firmware under QEMU and the host plant simulator:
// sensor samples in, actuator commands and tick costs out, one exchange per control tick.
#pragma once
#include <stddef.h>
#include <stdint.h>

#include "feeder/sample.hpp"

namespace feeder::pil {

// Frame: 0x7E, type, payload length, payload, CRC-16/MODBUS over type..payload (LSB first).
// Multi-byte fields little-endian. The link is lossless (a socket), so there is no stuffing: a
// receiver that meets a bad CRC drops the frame and looks for the next 0x7E.
constexpr uint8_t kSync = 0x7E;
constexpr uint8_t kMaxPayload = 64;

enum class MsgType : uint8_t {
    kBoot = 1,    // firmware -> host: it (re)started; BootMsg
    kTick = 2,    // firmware -> host: a control tick begins; TickMsg (asks for the sample)
    kSample = 3,  // host -> firmware: the sensors of this tick; the tick number, SensorSample
    kHang = 4,    // host -> firmware, tests only: the main loop stops for good (no payload)
};

struct BootMsg {
    uint8_t reset_cause = 0;
    uint8_t configured = 0;         // a valid configuration came from the flash journal
    uint8_t mount_status = 0;       // FlashJournal::Status
    uint32_t static_ram_bytes = 0;  // .data + .bss + stack region, from the linker symbols
    uint32_t stack_bytes = 0;       // size of the stack region
};

// Sent at the start of tick k, by the tick interrupt (so also while the main loop is hung): the actuator command of tick k-1 (the plant applies it over the
// coming period, as the motor driver holds it on the chip) and the cost figures of tick k-1.
struct TickMsg {
    uint32_t tick = 0;
    float motor_duty = 0.0f;
    uint8_t release = 0;
    uint8_t dose_state = 0;
    uint8_t pipeline = 0;
    uint8_t controller = 0;
    uint32_t tick_cycles = 0;
    uint32_t stack_used_bytes = 0;
    uint32_t missed_ticks = 0;
    float mass_g = 0.0f;
    uint32_t dose_id = 0;   // the running (or last) dose
    uint32_t exchange = 0;  // numbers this request: the sample that answers it echoes it
};

// Encoders return the frame length written to `out` (at least kMaxPayload + 5 bytes).
size_t encode_boot(const BootMsg& m, uint8_t* out);
size_t encode_tick(const TickMsg& m, uint8_t* out);
// The sample answers the TickMsg of the same tick number: a late answer is told from the next.
size_t encode_sample(uint32_t tick, const SensorSample& s, uint8_t* out);
size_t encode_hang(uint8_t* out);
bool decode_boot(const uint8_t* payload, uint8_t len, BootMsg* m);
bool decode_tick(const uint8_t* payload, uint8_t len, TickMsg* m);
bool decode_sample(const uint8_t* payload, uint8_t len, uint32_t* tick, SensorSample* s);

// Byte-at-a-time frame receiver.
class FrameReader {
public:
    // True when `b` completed a frame with a good CRC; type() and payload() are then valid
    // until the next push.
    bool push(uint8_t b);
    MsgType type() const { return static_cast<MsgType>(type_); }
    const uint8_t* payload() const { return buf_; }
    uint8_t length() const { return len_; }
    uint32_t crc_errors() const { return crc_errors_; }

private:
    enum class St : uint8_t { kHunt, kType, kLen, kData, kCrc0, kCrc1 };
    St st_ = St::kHunt;
    uint8_t type_ = 0, len_ = 0, got_ = 0, crc_lo_ = 0;
    uint8_t buf_[kMaxPayload] = {};
    uint32_t crc_errors_ = 0;
};

}  // namespace feeder::pil
