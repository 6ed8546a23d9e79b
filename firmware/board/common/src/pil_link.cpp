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
    void put(const T& v) {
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
    void get(T* v) {
        if (n_ + sizeof *v > len_) {
            ok_ = false;
            return;
        }
        memcpy(v, p_ + n_, sizeof *v);
        n_ = static_cast<uint8_t>(n_ + sizeof *v);
    }
    bool done() const { return ok_ && n_ == len_; }  // every field, and nothing more

private:
    const uint8_t* p_;
    uint8_t len_, n_ = 0;
    bool ok_ = true;
};

}  // namespace

size_t encode_boot(const BootMsg& m, uint8_t* out) {
    Writer w(out);
    w.put(m.reset_cause);
    w.put(m.configured);
    w.put(m.mount_status);
    w.put(m.static_ram_bytes);
    w.put(m.stack_bytes);
    return w.finish(MsgType::kBoot);
}

bool decode_boot(const uint8_t* payload, uint8_t len, BootMsg* m) {
    Reader r(payload, len);
    r.get(&m->reset_cause);
    r.get(&m->configured);
    r.get(&m->mount_status);
    r.get(&m->static_ram_bytes);
    r.get(&m->stack_bytes);
    return r.done();
}

size_t encode_tick(const TickMsg& m, uint8_t* out) {
    Writer w(out);
    w.put(m.tick);
    w.put(m.motor_duty);
    w.put(m.release);
    w.put(m.dose_state);
    w.put(m.pipeline);
    w.put(m.controller);
    w.put(m.tick_cycles);
    w.put(m.stack_used_bytes);
    w.put(m.missed_ticks);
    w.put(m.mass_g);
    w.put(m.dose_id);
    w.put(m.exchange);
    return w.finish(MsgType::kTick);
}

bool decode_tick(const uint8_t* payload, uint8_t len, TickMsg* m) {
    Reader r(payload, len);
    r.get(&m->tick);
    r.get(&m->motor_duty);
    r.get(&m->release);
    r.get(&m->dose_state);
    r.get(&m->pipeline);
    r.get(&m->controller);
    r.get(&m->tick_cycles);
    r.get(&m->stack_used_bytes);
    r.get(&m->missed_ticks);
    r.get(&m->mass_g);
    r.get(&m->dose_id);
    r.get(&m->exchange);
    return r.done();
}

size_t encode_sample(uint32_t tick, const SensorSample& s, uint8_t* out) {
    Writer w(out);
    w.put(tick);
    w.put(s.load_counts);
    const uint8_t flags = static_cast<uint8_t>((s.load_new ? 1 : 0) | (s.imu_new ? 2 : 0));
    w.put(flags);
    w.put(s.pitch_rad);
    w.put(s.roll_rad);
    for (float g : s.gyro_rad_s) w.put(g);
    for (float a : s.accel_m_s2) w.put(a);
    w.put(s.encoder_counts);
    return w.finish(MsgType::kSample);
}

bool decode_sample(const uint8_t* payload, uint8_t len, uint32_t* tick, SensorSample* s) {
    Reader r(payload, len);
    uint8_t flags = 0;
    r.get(tick);
    r.get(&s->load_counts);
    r.get(&flags);
    r.get(&s->pitch_rad);
    r.get(&s->roll_rad);
    for (float& g : s->gyro_rad_s) r.get(&g);
    for (float& a : s->accel_m_s2) r.get(&a);
    r.get(&s->encoder_counts);
    s->load_new = (flags & 1) != 0;
    s->imu_new = (flags & 2) != 0;
    return r.done();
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
