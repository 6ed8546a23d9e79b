// RtuLine: libmodbus RTU master of one line, with error classification, retries and raw broadcasts.
#include "feeder/bus/rtu_line.hpp"

#include <modbus/modbus.h>

#include <cerrno>
#include <cstring>
#include <thread>
#include <vector>

namespace feeder::bus {

const char* to_string(BusErrorKind k) {
    switch (k) {
        case BusErrorKind::kTimeout: return "timeout";
        case BusErrorKind::kCrc: return "crc";
        case BusErrorKind::kBadFrame: return "bad_frame";
        case BusErrorKind::kException: return "exception";
        case BusErrorKind::kIo: return "io";
    }
    return "?";
}

RtuLine::RtuLine(RtuLineOptions opt) : opt_(std::move(opt)) { open(); }

RtuLine::~RtuLine() { close(); }

void RtuLine::open() {
    ctx_ = modbus_new_rtu(opt_.path.c_str(), opt_.baud, 'N', 8, 1);
    if (ctx_ == nullptr)
        throw BusError(BusErrorKind::kIo, 0, 0, "modbus_new_rtu(" + opt_.path + "): " + modbus_strerror(errno));
    if (modbus_connect(ctx_) != 0) {
        const std::string e = modbus_strerror(errno);
        modbus_free(ctx_);
        ctx_ = nullptr;
        throw BusError(BusErrorKind::kIo, 0, 0, "cannot open " + opt_.path + ": " + e);
    }
    // RS-485 direction control by the driver where there is one; a pty (feeder-sitl) or an
    // adapter that switches itself answers ENOTTY, which is harmless.
    (void)modbus_rtu_set_serial_mode(ctx_, MODBUS_RTU_RS485);
    const auto us = [](std::chrono::milliseconds ms) { return static_cast<uint32_t>(ms.count() * 1000); };
    modbus_set_response_timeout(ctx_, us(opt_.response_timeout) / 1000000, us(opt_.response_timeout) % 1000000);
    modbus_set_byte_timeout(ctx_, us(opt_.byte_timeout) / 1000000, us(opt_.byte_timeout) % 1000000);
    // recovery is ours (flush and repeat); libmodbus's own would sleep and reconnect behind our back
    modbus_set_error_recovery(ctx_, MODBUS_ERROR_RECOVERY_NONE);
}

void RtuLine::set_response_timeout(std::chrono::milliseconds t) {
    if (ctx_ == nullptr) return;
    const auto us = static_cast<uint32_t>(t.count() * 1000);
    modbus_set_response_timeout(ctx_, us / 1000000, us % 1000000);
}

void RtuLine::close() {
    if (ctx_ == nullptr) return;
    modbus_close(ctx_);
    modbus_free(ctx_);
    ctx_ = nullptr;
}

namespace {
BusErrorKind classify(int err) {
    if (err == ETIMEDOUT) return BusErrorKind::kTimeout;
    if (err == EMBBADCRC) return BusErrorKind::kCrc;
    if (err > MODBUS_ENOBASE && err <= EMBXGTAR) return BusErrorKind::kException;
    if (err == EMBBADDATA || err == EMBBADEXC || err == EMBUNKEXC || err == EMBMDATA || err == EMBBADSLAVE)
        return BusErrorKind::kBadFrame;
    return BusErrorKind::kIo;
}
}  // namespace

template <class F>
void RtuLine::transact(int unit, const char* what, int retries, F&& f) {
    if (retries < 0) retries = opt_.retries;
    for (int attempt = 0;; ++attempt) {
        if (ctx_ == nullptr) {
            // the port went away (USB adapter unplugged): try to get it back on every request
            try {
                open();
            } catch (const BusError&) {
                ++stats_.failures;
                throw;
            }
        }
        modbus_set_slave(ctx_, unit);
        ++stats_.requests;
        if (f(ctx_) >= 0) return;
        const int err = errno;
        const BusErrorKind kind = classify(err);
        switch (kind) {
            case BusErrorKind::kTimeout: ++stats_.timeouts; break;
            case BusErrorKind::kCrc: ++stats_.crc_errors; break;
            case BusErrorKind::kBadFrame: ++stats_.bad_frames; break;
            case BusErrorKind::kException: ++stats_.exceptions; break;
            case BusErrorKind::kIo: break;
        }
        // whatever is left of a broken or late answer must not be taken for the next one
        if (kind != BusErrorKind::kIo) modbus_flush(ctx_);
        if (kind == BusErrorKind::kIo) close();
        if (kind == BusErrorKind::kException || attempt >= retries) {
            ++stats_.failures;
            throw BusError(kind, unit, kind == BusErrorKind::kException ? err - MODBUS_ENOBASE : 0,
                           std::string(what) + " unit " + std::to_string(unit) + ": " + modbus_strerror(err));
        }
        ++stats_.retries;
    }
}

void RtuLine::read_input(int unit, uint16_t addr, uint16_t n, uint16_t* out, int retries) {
    transact(unit, "read input", retries, [&](_modbus* c) { return modbus_read_input_registers(c, addr, n, out); });
}

void RtuLine::read_holding(int unit, uint16_t addr, uint16_t n, uint16_t* out, int retries) {
    transact(unit, "read holding", retries, [&](_modbus* c) { return modbus_read_registers(c, addr, n, out); });
}

void RtuLine::write_multiple(int unit, uint16_t addr, uint16_t n, const uint16_t* values, int retries) {
    transact(unit, "write multiple", retries, [&](_modbus* c) { return modbus_write_registers(c, addr, n, values); });
}

void RtuLine::write_single(int unit, uint16_t addr, uint16_t value, int retries) {
    transact(unit, "write single", retries, [&](_modbus* c) { return modbus_write_register(c, addr, value); });
}

void RtuLine::send_raw(const uint8_t* req, int len) {
    if (ctx_ == nullptr) open();
    modbus_set_slave(ctx_, MODBUS_BROADCAST_ADDRESS);
    ++stats_.requests;
    // modbus_send_raw_request adds the CRC and does not wait for an answer
    if (modbus_send_raw_request(ctx_, req, len) < 0) {
        const std::string e = modbus_strerror(errno);
        ++stats_.failures;
        close();
        throw BusError(BusErrorKind::kIo, 0, 0, "broadcast: " + e);
    }
    std::this_thread::sleep_for(opt_.broadcast_turnaround);
    modbus_flush(ctx_);  // nothing should answer; drop whatever did
}

void RtuLine::broadcast_single(uint16_t addr, uint16_t value) {
    const uint8_t req[] = {0,
                           0x06,
                           static_cast<uint8_t>(addr >> 8),
                           static_cast<uint8_t>(addr),
                           static_cast<uint8_t>(value >> 8),
                           static_cast<uint8_t>(value)};
    send_raw(req, sizeof req);
}

void RtuLine::broadcast_multiple(uint16_t addr, uint16_t n, const uint16_t* values) {
    std::vector<uint8_t> req = {0,
                                0x10,
                                static_cast<uint8_t>(addr >> 8),
                                static_cast<uint8_t>(addr),
                                static_cast<uint8_t>(n >> 8),
                                static_cast<uint8_t>(n),
                                static_cast<uint8_t>(2 * n)};
    for (uint16_t i = 0; i < n; ++i) {
        req.push_back(static_cast<uint8_t>(values[i] >> 8));
        req.push_back(static_cast<uint8_t>(values[i]));
    }
    send_raw(req.data(), static_cast<int>(req.size()));
}

}  // namespace feeder::bus
