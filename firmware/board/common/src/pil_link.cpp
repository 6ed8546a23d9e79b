// Frames of the processor-in-the-loop link (firmware under QEMU <-> host plant).
#include "feeder/board/pil_link.hpp"

#include <string.h>

#include "feeder/modbus_rtu.hpp"

namespace feeder::pil {

namespace {

class Writer {
public:
    explicit Writer(uint8_t* out) : p_(out + 3) {}
    template <typename T>
    void field(const T& v) {
        memcpy(p_ + n_, &v, sizeof v);  // both ends are little-endian (Cortex-M3, x86-64, arm64)
        n_ = static_cast<uint8_t>(n_ + sizeof v);
    }
    size_t finish(MsgType t) {
        uint8_t* f = p_ - 3;
        f[0] = kSync;
        f[1] = static_cast<uint8_t>(t);
        f[2] = n_;
        const uint16_t crc = modbus_crc16(f + 1, static_cast<size_t>(n_) + 2);
        p_[n_] = static_cast<uint8_t>(crc & 0xFF);
        p_[n_ + 1] = static_cast<uint8_t>(crc >> 8);
        return static_cast<size_t>(n_) + 5;
    }

private:
    uint8_t* p_;
    uint8_t n_ = 0;
};

class Reader {
public:
    Reader(const uint8_t* p, uint8_t len) : p_(p), len_(len) {}
    template <typename T>
    void field(T& v) {
        if (n_ + sizeof v > len_) {
            ok_ = false;
            return;
        }
        memcpy(&v, p_ + n_, sizeof v);
        n_ = static_cast<uint8_t>(n_ + sizeof v);
    }
    bool done() const { return ok_ && n_ == len_; }  // every field, and nothing more

private:
    const uint8_t* p_;
    uint8_t len_, n_ = 0;
    bool ok_ = true;
};

// One field list per message, walked by the Writer to encode and by the Reader to decode:
// the two directions cannot disagree on the order.
template <typename IO, typename M>
void boot_fields(IO& io, M& m) {
    io.field(m.reset_cause);
    io.field(m.configured);
    io.field(m.mount_status);
    io.field(m.static_ram_bytes);
    io.field(m.stack_bytes);
}

template <typename IO, typename M>
void tick_fields(IO& io, M& m) {
    io.field(m.tick);
    io.field(m.motor_duty);
    io.field(m.release);
    io.field(m.dose_state);
    io.field(m.pipeline);
    io.field(m.controller);
    io.field(m.tick_cycles);
    io.field(m.stack_used_bytes);
    io.field(m.missed_ticks);
    io.field(m.mass_g);
    io.field(m.dose_id);
    io.field(m.exchange);
}

// The sample's two flags travel as one byte.
struct SampleWire {
    uint32_t exchange = 0;
    int32_t load_counts = 0;
    uint8_t flags = 0;
    float pitch_rad = 0.0f, roll_rad = 0.0f;
    float gyro_rad_s[3] = {};
    float accel_m_s2[3] = {};
    uint32_t encoder_counts = 0;
};

template <typename IO, typename M>
void sample_fields(IO& io, M& m) {
    io.field(m.exchange);
    io.field(m.load_counts);
    io.field(m.flags);
    io.field(m.pitch_rad);
    io.field(m.roll_rad);
    for (auto& g : m.gyro_rad_s) io.field(g);
    for (auto& a : m.accel_m_s2) io.field(a);
    io.field(m.encoder_counts);
}

}  // namespace

size_t encode_hang(uint8_t* out) { return Writer(out).finish(MsgType::kHang); }

size_t encode_boot(const BootMsg& m, uint8_t* out) {
    Writer w(out);
    boot_fields(w, m);
    return w.finish(MsgType::kBoot);
}

bool decode_boot(const uint8_t* payload, uint8_t len, BootMsg* m) {
    Reader r(payload, len);
    boot_fields(r, *m);
    return r.done();
}

size_t encode_tick(const TickMsg& m, uint8_t* out) {
    Writer w(out);
    tick_fields(w, m);
    return w.finish(MsgType::kTick);
}

bool decode_tick(const uint8_t* payload, uint8_t len, TickMsg* m) {
    Reader r(payload, len);
    tick_fields(r, *m);
    return r.done();
}

size_t encode_sample(uint32_t tick, const SensorSample& s, uint8_t* out) {
    SampleWire x;
    x.exchange = tick;
    x.load_counts = s.load_counts;
    x.flags = static_cast<uint8_t>((s.load_new ? 1 : 0) | (s.imu_new ? 2 : 0));
    x.pitch_rad = s.pitch_rad;
    x.roll_rad = s.roll_rad;
    for (int i = 0; i < 3; ++i) {
        x.gyro_rad_s[i] = s.gyro_rad_s[i];
        x.accel_m_s2[i] = s.accel_m_s2[i];
    }
    x.encoder_counts = s.encoder_counts;
    Writer w(out);
    sample_fields(w, x);
    return w.finish(MsgType::kSample);
}

bool decode_sample(const uint8_t* payload, uint8_t len, uint32_t* tick, SensorSample* s) {
    SampleWire x;
    Reader r(payload, len);
    sample_fields(r, x);
    if (!r.done()) return false;
    *tick = x.exchange;
    s->load_counts = x.load_counts;
    s->load_new = (x.flags & 1) != 0;
    s->imu_new = (x.flags & 2) != 0;
    s->pitch_rad = x.pitch_rad;
    s->roll_rad = x.roll_rad;
    for (int i = 0; i < 3; ++i) {
        s->gyro_rad_s[i] = x.gyro_rad_s[i];
        s->accel_m_s2[i] = x.accel_m_s2[i];
    }
    s->encoder_counts = x.encoder_counts;
    return true;
}

bool FrameReader::push(uint8_t b) {
    switch (st_) {
        case St::kHunt:
            if (b == kSync) st_ = St::kType;
            return false;
        case St::kType:
            type_ = b;
            st_ = St::kLen;
            return false;
        case St::kLen:
            if (b > kMaxPayload) {
                st_ = b == kSync ? St::kType : St::kHunt;
                return false;
            }
            len_ = b;
            got_ = 0;
            st_ = len_ == 0 ? St::kCrc0 : St::kData;
            return false;
        case St::kData:
            buf_[got_++] = b;
            if (got_ == len_) st_ = St::kCrc0;
            return false;
        case St::kCrc0:
            crc_lo_ = b;
            st_ = St::kCrc1;
            return false;
        case St::kCrc1: {
            st_ = St::kHunt;
            uint8_t head[2] = {type_, len_};
            // CRC over type, len, payload: computed in two parts (the payload is in buf_)
            uint16_t crc = 0xFFFF;
            auto feed = [&crc](const uint8_t* d, size_t n) {
                for (size_t i = 0; i < n; ++i) {
                    crc = static_cast<uint16_t>(crc ^ d[i]);
                    for (int k = 0; k < 8; ++k)
                        crc = static_cast<uint16_t>((crc & 1) ? (crc >> 1) ^ 0xA001u : crc >> 1);
                }
            };
            feed(head, 2);
            feed(buf_, len_);
            if (crc == static_cast<uint16_t>(crc_lo_ | (b << 8))) return true;
            ++crc_errors_;
            return false;
        }
    }
    return false;
}

}  // namespace feeder::pil
