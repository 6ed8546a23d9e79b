// Modbus RTU slave: CRC-16, the t1.5/t3.5 framer, PDU dispatch (0x03 0x04 0x06 0x08 0x10) and DE control.
#include "feeder/modbus_rtu.hpp"

namespace feeder {

namespace {

// CRC of each 4-bit value: two lookups per byte in 32 bytes of flash instead of 512 for a
// byte table; a 256-byte frame still takes well under 0.1 ms at 72 MHz.
constexpr uint16_t kCrcNibble[16] = {
    0x0000, 0xCC01, 0xD801, 0x1400, 0xF001, 0x3C00, 0x2800, 0xE401,
    0xA001, 0x6C00, 0x7800, 0xB401, 0x5000, 0x9C01, 0x8801, 0x4400,
};

// Above 19200 baud the spec fixes the timers instead of scaling them (2.5.1.1).
constexpr uint32_t kFastBaud = 19200;
constexpr uint32_t kFastT15Us = 750;
constexpr uint32_t kFastT35Us = 1750;
constexpr uint32_t kBitsPerChar = 11;  // start + 8 data + parity (or 2nd stop) + stop
// DE watchdog: the transmission itself plus this much board latency before DE is forced off.
constexpr uint32_t kTxMarginUs = 20000;

uint16_t be16(const uint8_t* p) { return static_cast<uint16_t>((p[0] << 8) | p[1]); }

void put_be16(uint8_t* p, uint16_t v) {
    p[0] = static_cast<uint8_t>(v >> 8);
    p[1] = static_cast<uint8_t>(v & 0xFFu);
}

size_t exception_pdu(uint8_t fn, uint8_t code, uint8_t* resp) {
    resp[0] = static_cast<uint8_t>(fn | 0x80u);
    resp[1] = code;
    return 2;
}

// A bank returning a code the spec does not define must not put garbage on the wire.
uint8_t sanitize_exception(uint8_t code) {
    switch (code) {
        case 1:
        case 2:
        case 3:
        case 4:
        case 5:
        case 6:
        case 8:
        case 0x0A:
        case 0x0B: return code;
        default: return kMbServerDeviceFailure;
    }
}

// Elapsed time that tolerates a timestamp slightly newer than `now` (byte queued by the ISR
// after the main loop read the clock): that counts as no time, not as 71 minutes.
uint32_t elapsed_us(uint32_t now_us, uint32_t then_us) {
    const uint32_t d = now_us - then_us;
    return d > 0x80000000u ? 0u : d;
}

uint32_t scaled_us(uint32_t tenths_of_bits, uint32_t baud) {
    // tenths_of_bits * 1e5 / baud, rounded: 3.5 chars * 11 bits = 385 tenths. 32-bit is
    // enough (385e5 + baud / 2) and keeps the 64-bit division helper out of the image.
    return (tenths_of_bits * 100000u + baud / 2u) / baud;
}

}  // namespace

uint16_t modbus_crc16(const uint8_t* data, size_t len) {
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < len; ++i) {
        crc = static_cast<uint16_t>(crc ^ data[i]);
        crc = static_cast<uint16_t>((crc >> 4) ^ kCrcNibble[crc & 0x0Fu]);
        crc = static_cast<uint16_t>((crc >> 4) ^ kCrcNibble[crc & 0x0Fu]);
    }
    return crc;
}

size_t modbus_handle_pdu(const uint8_t* req, size_t req_len, bool broadcast, RegisterBank& bank, uint8_t* resp,
                         size_t resp_cap) {
    if (req == nullptr || resp == nullptr || req_len < 1 || resp_cap < kMbMaxPduBytes) return 0;
    const uint8_t fn = req[0];
    // One scratch array for reads and writes; zeroed so a sloppy bank cannot leak stack.
    uint16_t regs[kMbMaxReadCount];
    size_t n = 0;

    switch (fn) {
        case kMbReadHolding:
        case kMbReadInput: {
            if (broadcast) return 0;  // a read cannot be broadcast: no action, no reply
            if (req_len != 5) {
                n = exception_pdu(fn, kMbIllegalDataValue, resp);
                break;
            }
            const uint16_t addr = be16(req + 1);
            const uint16_t count = be16(req + 3);
            // Order of the spec's state diagrams: quantity (3), then address range (2), then the bank.
            if (count < 1 || count > kMbMaxReadCount) {
                n = exception_pdu(fn, kMbIllegalDataValue, resp);
                break;
            }
            if (static_cast<uint32_t>(addr) + count > 0x10000u) {
                n = exception_pdu(fn, kMbIllegalDataAddress, resp);
                break;
            }
            for (uint16_t i = 0; i < count; ++i) regs[i] = 0;
            const uint8_t code =
                fn == kMbReadHolding ? bank.read_holding(addr, count, regs) : bank.read_input(addr, count, regs);
            if (code != kMbOk) {
                n = exception_pdu(fn, sanitize_exception(code), resp);
                break;
            }
            resp[0] = fn;
            resp[1] = static_cast<uint8_t>(2u * count);
            for (uint16_t i = 0; i < count; ++i) put_be16(resp + 2 + 2u * i, regs[i]);
            n = 2u + 2u * count;
            break;
        }
        case kMbWriteSingle: {
            if (req_len != 5) {
                n = exception_pdu(fn, kMbIllegalDataValue, resp);
                break;
            }
            // Any 16-bit value is a legal encoding; whether it is acceptable is the bank's call.
            regs[0] = be16(req + 3);
            const uint8_t code = bank.write_holding(be16(req + 1), 1, regs, broadcast);
            if (code != kMbOk) {
                n = exception_pdu(fn, sanitize_exception(code), resp);
                break;
            }
            for (size_t i = 0; i < 5; ++i) resp[i] = req[i];  // the reply echoes the request
            n = 5;
            break;
        }
        case kMbWriteMultiple: {
            if (req_len < 6) {
                n = exception_pdu(fn, kMbIllegalDataValue, resp);
                break;
            }
            const uint16_t addr = be16(req + 1);
            const uint16_t count = be16(req + 3);
            const uint8_t byte_count = req[5];
            if (count < 1 || count > kMbMaxWriteCount || byte_count != 2u * count || req_len != 6u + byte_count) {
                n = exception_pdu(fn, kMbIllegalDataValue, resp);
                break;
            }
            if (static_cast<uint32_t>(addr) + count > 0x10000u) {
                n = exception_pdu(fn, kMbIllegalDataAddress, resp);
                break;
            }
            for (uint16_t i = 0; i < count; ++i) regs[i] = be16(req + 6 + 2u * i);
            const uint8_t code = bank.write_holding(addr, count, regs, broadcast);
            if (code != kMbOk) {
                n = exception_pdu(fn, sanitize_exception(code), resp);
                break;
            }
            for (size_t i = 0; i < 5; ++i) resp[i] = req[i];  // function, address, quantity
            n = 5;
            break;
        }
        case kMbDiagnostics: {
            if (req_len < 3) {
                n = exception_pdu(fn, kMbIllegalDataValue, resp);
                break;
            }
            if (be16(req + 1) != 0x0000) {
                n = exception_pdu(fn, kMbIllegalFunction, resp);
                break;
            }
            // Return query data: the request comes back unchanged (req_len <= 253 from the framer).
            if (req_len > resp_cap) {
                n = exception_pdu(fn, kMbIllegalDataValue, resp);
                break;
            }
            for (size_t i = 0; i < req_len; ++i) resp[i] = req[i];
            n = req_len;
            break;
        }
        default: n = exception_pdu(fn, kMbIllegalFunction, resp); break;
    }
    return broadcast ? 0 : n;
}

// ---------------------------------------------------------------- RtuSlave
bool RtuSlave::configure(uint8_t unit_address, uint32_t baud, RegisterBank* bank) {
    if (tx_ == Tx::kActive) set_de(false);  // never leave the line driven across a reconfigure
    tx_ = Tx::kNone;
    tx_len_ = 0;
    rx_len_ = 0;
    rx_bad_ = false;
    timer_started_ = false;
    tx_timer_started_ = false;
    const bool ok = unit_address >= 1 && unit_address <= kMbMaxUnitAddress && baud > 0 && bank != nullptr;
    rx_ = ok ? Rx::kInit : Rx::kOff;
    bank_ = ok ? bank : nullptr;
    unit_ = ok ? unit_address : 0;
    if (!ok) {
        char_us_ = t15_us_ = t35_us_ = 0;
        return false;
    }
    char_us_ = scaled_us(kBitsPerChar * 10u, baud);
    if (baud > kFastBaud) {
        t15_us_ = kFastT15Us;
        t35_us_ = kFastT35Us;
    } else {
        t15_us_ = scaled_us(kBitsPerChar * 15u, baud);
        t35_us_ = scaled_us(kBitsPerChar * 35u, baud);
    }
    return true;
}

void RtuSlave::set_tx_enable_hook(void (*hook)(bool on, void* ctx), void* ctx) {
    de_hook_ = hook;
    de_ctx_ = ctx;
}

void RtuSlave::set_de(bool on) {
    if (de_hook_ != nullptr) de_hook_(on, de_ctx_);
}

void RtuSlave::start_frame(uint8_t b, uint32_t now_us) {
    rx_buf_[0] = b;
    rx_len_ = 1;
    rx_bad_ = false;
    last_rx_us_ = now_us;
    rx_ = Rx::kReceiving;
}

void RtuSlave::on_byte(uint8_t b, uint32_t now_us) {
    // Half duplex: while we drive the line, what comes back is our own echo (RE not gated).
    if (tx_ == Tx::kActive) return;
    // Time the line was silent: timestamps mark the end of a character, so one character
    // time of the gap is the character itself.
    const uint32_t delta_us = elapsed_us(now_us, last_rx_us_);
    const uint32_t silence_us = delta_us > char_us_ ? delta_us - char_us_ : 0u;

    switch (rx_) {
        case Rx::kOff: return;
        case Rx::kInit:
            // A byte before t3.5 of silence restarts the initial wait (spec figure 14).
            if (!timer_started_ || silence_us < t35_us_) {
                timer_started_ = true;
                last_rx_us_ = now_us;
                return;
            }
            rx_ = Rx::kIdle;
            break;
        case Rx::kIdle: break;
        case Rx::kReceiving:
            if (silence_us >= t35_us_) {
                // poll() came too late to see the end of the previous frame: close it now.
                finish_frame();
                break;
            }
            last_rx_us_ = now_us;
            if (rx_bad_) return;
            if (silence_us > t15_us_) {
                ++counters_.framing_errors;
                rx_bad_ = true;
                return;
            }
            if (rx_len_ >= kMbMaxAduBytes) {
                ++counters_.overruns;
                rx_bad_ = true;
                return;
            }
            rx_buf_[rx_len_++] = b;
            return;
    }
    // A new frame starts. A reply not yet taken would now collide with the master's next
    // request: it is stale, drop it.
    if (tx_ == Tx::kPending) {
        tx_ = Tx::kNone;
        tx_len_ = 0;
        ++counters_.responses_dropped;
    }
    start_frame(b, now_us);
}

void RtuSlave::on_rx_error(uint32_t now_us) {
    if (rx_ == Rx::kOff || tx_ == Tx::kActive) return;
    if (rx_ == Rx::kReceiving) {
        if (!rx_bad_) ++counters_.framing_errors;
        rx_bad_ = true;
        last_rx_us_ = now_us;
    } else if (rx_ == Rx::kInit) {
        timer_started_ = true;
        last_rx_us_ = now_us;
    } else {
        // The garbled character began a frame that cannot be valid; swallow it to its end.
        ++counters_.framing_errors;
        rx_len_ = 0;
        rx_bad_ = true;
        last_rx_us_ = now_us;
        rx_ = Rx::kReceiving;
    }
}

void RtuSlave::poll(uint32_t now_us) {
    switch (rx_) {
        case Rx::kOff: return;
        case Rx::kInit:
            if (!timer_started_) {
                timer_started_ = true;
                last_rx_us_ = now_us;
            } else if (elapsed_us(now_us, last_rx_us_) >= t35_us_) {
                rx_ = Rx::kIdle;
            }
            break;
        case Rx::kReceiving:
            if (elapsed_us(now_us, last_rx_us_) >= t35_us_) finish_frame();
            break;
        case Rx::kIdle: break;
    }

    // DE watchdog: a lost TC interrupt must not hold the whole multi-drop line.
    if (tx_ == Tx::kActive) {
        if (!tx_timer_started_) {
            tx_timer_started_ = true;
            tx_start_us_ = now_us;
        } else if (elapsed_us(now_us, tx_start_us_) > static_cast<uint32_t>(tx_len_) * char_us_ + kTxMarginUs) {
            ++counters_.tx_timeouts;
            on_tx_complete();
        }
    }
}

void RtuSlave::finish_frame() {
    rx_ = Rx::kIdle;
    const size_t len = rx_len_;
    rx_len_ = 0;
    if (rx_bad_) {  // already counted when it went bad
        rx_bad_ = false;
        return;
    }
    if (len < 4) {  // address + function + CRC is the shortest frame
        ++counters_.framing_errors;
        return;
    }
    const uint16_t crc = modbus_crc16(rx_buf_, len - 2);
    if (rx_buf_[len - 2] != static_cast<uint8_t>(crc & 0xFFu) || rx_buf_[len - 1] != static_cast<uint8_t>(crc >> 8)) {
        ++counters_.crc_errors;
        return;
    }
    const uint8_t addr = rx_buf_[0];
    const bool broadcast = addr == kMbBroadcastAddress;
    if (!broadcast && addr != unit_) {
        ++counters_.frames_other;
        return;
    }
    ++counters_.frames_ok;
    if (broadcast) ++counters_.broadcasts;

    const size_t n = modbus_handle_pdu(rx_buf_ + 1, len - 3, broadcast, *bank_, tx_buf_ + 1, kMbMaxAduBytes - 3);
    if (n == 0) return;
    tx_buf_[0] = unit_;
    const uint16_t out_crc = modbus_crc16(tx_buf_, n + 1);
    tx_buf_[n + 1] = static_cast<uint8_t>(out_crc & 0xFFu);
    tx_buf_[n + 2] = static_cast<uint8_t>(out_crc >> 8);
    tx_len_ = n + 3;
    tx_ = Tx::kPending;
}

bool RtuSlave::take_response(const uint8_t*& data, size_t& len) {
    if (tx_ != Tx::kPending) return false;
    tx_ = Tx::kActive;
    tx_timer_started_ = false;
    set_de(true);
    ++counters_.responses_sent;
    if (tx_buf_[1] & 0x80u) ++counters_.exceptions_sent;
    data = tx_buf_;
    len = tx_len_;
    return true;
}

void RtuSlave::on_tx_complete() {
    if (tx_ != Tx::kActive) return;
    set_de(false);
    tx_ = Tx::kNone;
    tx_len_ = 0;
    // The master waits t3.5 after our last byte before its next request; nothing to time here.
    rx_ = Rx::kIdle;
    rx_len_ = 0;
    rx_bad_ = false;
}

}  // namespace feeder
