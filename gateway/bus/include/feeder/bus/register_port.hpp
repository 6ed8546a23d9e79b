// RegisterPort: how gateway code (commissioning) reaches a unit's remote registers through its bridge; no DDS here.
#pragma once
#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "feeder/bus/messages.hpp"

namespace feeder::bus {

// Modbus function codes of the register tunnel (RegisterRequest::function).
inline constexpr uint8_t kFcReadHolding = 3;
inline constexpr uint8_t kFcReadInput = 4;
inline constexpr uint8_t kFcWriteSingle = 6;
inline constexpr uint8_t kFcWriteMultiple = 16;

// The transport of one register transaction to a unit and its answer. The DDS implementation is
// DdsRegisterClient (feeder/bus/dds_register_client.hpp, target feeder_bus_dds); tests of the
// commissioning logic implement call() over a simulated unit instead, without DDS.
class RegisterPort {
public:
    virtual ~RegisterPort() = default;

    // Blocking and thread-safe. Returns the bridge's RegisterReply to r, or one with status
    // register_status::kTimeout (reason says so) when none came within timeout. r.request_id 0:
    // the port picks its next id; the reply carries the id used.
    virtual RegisterReply call(const RegisterRequest& r, std::chrono::milliseconds timeout) = 0;

    // Convenience requests built on call(). bus "" = the bridge's only line.
    RegisterReply read_holding(const std::string& bus, int unit, uint16_t address, uint16_t count,
                               std::chrono::milliseconds timeout);
    RegisterReply read_input(const std::string& bus, int unit, uint16_t address, uint16_t count,
                             std::chrono::milliseconds timeout);
    RegisterReply write_single(const std::string& bus, int unit, uint16_t address, uint16_t value,
                               std::chrono::milliseconds timeout);
    // FC 16 of all of words (at most kMaxWriteWords: more is refused locally, status refused).
    RegisterReply write_multiple(const std::string& bus, int unit, uint16_t address, const std::vector<uint16_t>& words,
                                 std::chrono::milliseconds timeout);
};

// The request for one transaction (words: the values of a write, else empty).
RegisterRequest make_register_request(const std::string& bus, int unit, uint8_t function, uint16_t address,
                                      uint16_t count, const std::vector<uint16_t>& words = {});
// An answer made without the unit (refusal, busy, timeout ...): bus, unit and id of r.
RegisterReply make_register_reply(const RegisterRequest& r, uint8_t status, std::string reason);
inline bool ok(const RegisterReply& r) { return r.status == register_status::kOk; }
// "ok", "exception 02", "refused: <reason>" ... for logs and errors.
std::string describe(const RegisterReply& r);

}  // namespace feeder::bus
