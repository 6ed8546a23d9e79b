// RegisterPort's convenience requests, and replies made without a unit (refusals, timeouts).
#include "feeder/bus/register_port.hpp"

#include <algorithm>
#include <utility>

#include "feeder/proto/registers.hpp"

namespace feeder::bus {

RegisterRequest make_register_request(const std::string& bus, int unit, uint8_t function, uint16_t address,
                                      uint16_t count, const std::vector<uint16_t>& words) {
    RegisterRequest r;
    r.bus = bus;
    r.unit = unit;
    r.function = function;
    r.address = address;
    r.count = count;
    std::copy_n(words.begin(), std::min(words.size(), r.words.size()), r.words.begin());
    return r;
}

RegisterReply make_register_reply(const RegisterRequest& r, uint8_t status, std::string reason) {
    RegisterReply m;
    m.bus = r.bus;
    m.unit = r.unit;
    m.request_id = r.request_id;
    m.status = status;
    m.reason = std::move(reason);
    return m;
}

std::string describe(const RegisterReply& r) {
    const char* s = register_status::name(r.status);
    std::string out = s != nullptr ? s : "status " + std::to_string(r.status);
    if (r.status == register_status::kException) out += " " + std::to_string(r.exception_code);
    if (!r.reason.empty()) out += ": " + r.reason;
    return out;
}

RegisterReply RegisterPort::read_holding(const std::string& bus, int unit, uint16_t address, uint16_t count,
                                         std::chrono::milliseconds timeout) {
    return call(make_register_request(bus, unit, kFcReadHolding, address, count), timeout);
}

RegisterReply RegisterPort::read_input(const std::string& bus, int unit, uint16_t address, uint16_t count,
                                       std::chrono::milliseconds timeout) {
    return call(make_register_request(bus, unit, kFcReadInput, address, count), timeout);
}

RegisterReply RegisterPort::write_single(const std::string& bus, int unit, uint16_t address, uint16_t value,
                                         std::chrono::milliseconds timeout) {
    return call(make_register_request(bus, unit, kFcWriteSingle, address, 1, {value}), timeout);
}

RegisterReply RegisterPort::write_multiple(const std::string& bus, int unit, uint16_t address,
                                           const std::vector<uint16_t>& words, std::chrono::milliseconds timeout) {
    const RegisterRequest r = make_register_request(
        bus, unit, kFcWriteMultiple, address, static_cast<uint16_t>(std::min<size_t>(words.size(), 0xFFFF)), words);
    // more than one request carries would be cut to the array: refused here, never sent in part
    if (words.empty() || words.size() > proto::kMaxWriteWords)
        return make_register_reply(r, register_status::kRefused,
                                   "write of " + std::to_string(words.size()) + " registers: 1.." +
                                       std::to_string(proto::kMaxWriteWords) + " per request");
    return call(r, timeout);
}

}  // namespace feeder::bus
