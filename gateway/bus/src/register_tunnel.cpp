// Register tunnel checks against the schema's remote blocks, and the tunnelled transaction on the line.
#include "feeder/bus/register_tunnel.hpp"

#include <array>
#include <cstdio>

#include "feeder/bus/line_budget.hpp"
#include "feeder/bus/register_port.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::bus {
namespace p = feeder::proto;

// Doses go only through DoseCommandMsg, which the bridge runs exactly once (persisted, reconciled
// with the unit's journal). A dose started through the tunnel would bypass all of that.
static_assert((p::kBlocks[p::kBlockDoseCommand].flags & p::kRemote) == 0, "dose_command must never be remote");
static_assert(std::tuple_size_v<decltype(RegisterRequest::words)> >= p::kMaxWriteWords, "a full write fits");
static_assert(std::tuple_size_v<decltype(RegisterReply::words)> >= p::kMaxReadWords, "a full read fits");

namespace {

std::string hex4(uint32_t v) {
    char b[8];
    std::snprintf(b, sizeof b, "0x%04X", static_cast<unsigned>(v & 0xFFFFu));
    return b;
}

const char* exception_name(int code) {
    switch (code) {
        case p::kExIllegalFunction: return "illegal function";
        case p::kExIllegalDataAddress: return "illegal data address";
        case p::kExIllegalDataValue: return "illegal data value (range, key or CRC)";
        case p::kExServerDeviceFailure: return "device failure (flash write)";
        case p::kExServerDeviceBusy: return "device busy (a dose is running)";
        default: return "unknown exception";
    }
}

}  // namespace

std::string check_register_request(const RegisterRequest& r) {
    const bool read = r.function == kFcReadHolding || r.function == kFcReadInput;
    const bool write = r.function == kFcWriteSingle || r.function == kFcWriteMultiple;
    if (!read && !write) return "function " + std::to_string(r.function) + " not supported: 3 or 4 read, 6 or 16 write";
    if (r.count == 0) return "count 0: nothing to read or write";
    if (r.function == kFcWriteSingle && r.count != 1) return "function 6 writes one register (count 1); use 16";
    const uint16_t limit = read ? p::kMaxReadWords : p::kMaxWriteWords;
    if (r.count > limit)
        return "count " + std::to_string(r.count) + " is more than one request carries (" + std::to_string(limit) + ")";
    const uint8_t table = r.function == kFcReadInput ? p::kInput : p::kHolding;
    const p::BlockInfo* b = nullptr;
    for (const p::BlockInfo& bi : p::kBlocks)
        if (bi.table == table && r.address >= bi.first && r.address < bi.first + bi.words) b = &bi;
    if (b == nullptr)
        return hex4(r.address) + " is in no block of the " + (table == p::kInput ? "input" : "holding") +
               " registers (function " + std::to_string(r.function) + ")";
    const std::string name = b->name;
    if ((b->flags & p::kRemote) == 0) {
        if (b == &p::kBlocks[p::kBlockDoseCommand])
            return "dose_command is not remote: doses go only through DoseCommandMsg (exactly once)";
        return "block " + name + " is not reachable through the tunnel (not remote)";
    }
    if (static_cast<uint32_t>(r.address) + r.count > static_cast<uint32_t>(b->first) + b->words)
        return hex4(r.address) + "+" + std::to_string(r.count) + " runs past the end of " + name + " (" +
               hex4(b->first + b->words - 1u) + "): one request, one block";
    if (read && (b->access & p::kRead) == 0) return "block " + name + " is write-only: read it back elsewhere";
    if (write && (b->access & p::kWrite) == 0) return "block " + name + " is read-only";
    if (write && (b->flags & p::kAtomic) != 0 &&
        (r.function != kFcWriteMultiple || r.address != b->first || r.count != b->words))
        return "block " + name + " is atomic: write all " + std::to_string(b->words) + " registers in one function 16";
    return {};
}

namespace {
// The update writes that erase or program the unit's flash before it answers: begin (the header
// page and the record page), a block that completes a page (erase + 512 half-words + read-back),
// commit (the CRC over the image in flash, the magic). docs/firmware-update.md: over ~100 ms.
bool flash_write(const RegisterRequest& r) {
    return r.function == kFcWriteMultiple &&
           (r.address == p::kRegUpbImageBytes || r.address == p::kRegUpkNumber || r.address == p::kRegUpmImageCrc32);
}
// Restores the line's own reply timeout however the request ends.
struct LongerReply {
    RtuLine& line;
    bool on;
    LongerReply(RtuLine& l, bool o) : line(l), on(o) {
        if (on) line.set_response_timeout(kUpdateWriteTimeout);
    }
    ~LongerReply() {
        if (on) line.set_response_timeout(line.options().response_timeout);
    }
    LongerReply(const LongerReply&) = delete;
    LongerReply& operator=(const LongerReply&) = delete;
};
}  // namespace

RegisterReply run_register_request(RtuLine& line, const RegisterRequest& r) {
    RegisterReply out = make_register_reply(r, register_status::kOk, "");
    const LongerReply longer(line, flash_write(r) && line.options().response_timeout < kUpdateWriteTimeout);
    try {
        switch (r.function) {
            case kFcReadHolding: line.read_holding(r.unit, r.address, r.count, out.words.data()); break;
            case kFcReadInput: line.read_input(r.unit, r.address, r.count, out.words.data()); break;
            case kFcWriteSingle: line.write_single(r.unit, r.address, r.words[0]); break;
            case kFcWriteMultiple: line.write_multiple(r.unit, r.address, r.count, r.words.data()); break;
            default: return make_register_reply(r, register_status::kRefused, "function not supported");
        }
        out.count = r.count;
    } catch (const BusError& e) {
        out.words.fill(0);
        if (e.kind() == BusErrorKind::kException) {
            out.status = register_status::kException;
            out.exception_code = static_cast<uint8_t>(e.exception_code());
            out.reason = "unit answered exception " + std::to_string(e.exception_code()) + ": " +
                         exception_name(e.exception_code());
        } else {
            out.status = register_status::kTimeout;
            out.reason = std::string("no valid answer from the unit (") + to_string(e.kind()) + ") after the retries";
        }
    }
    return out;
}

std::chrono::microseconds register_request_time(const RegisterRequest& r, int baud) {
    // a read's answer and a write's request both carry 2 x count bytes, the other frame 8: the
    // same bytes as a live-state poll of `count` words
    LineBudgetInput in;
    in.baud = baud;
    in.words = r.function == kFcWriteSingle ? 1 : r.count;
    return std::chrono::microseconds(static_cast<int64_t>(compute_line_budget(in).poll_ms * 1000.0));
}

}  // namespace feeder::bus
