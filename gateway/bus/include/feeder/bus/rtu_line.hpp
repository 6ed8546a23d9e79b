// One RS-485 line as a libmodbus RTU master: timeouts, retries and a typed error; used from one thread only.
#pragma once
#include <chrono>
#include <cstdint>
#include <stdexcept>
#include <string>

struct _modbus;  // NOLINT(bugprone-reserved-identifier): libmodbus's own name for modbus_t, kept out of this header

namespace feeder::bus {

// Why a request failed. Timeouts and CRC errors are the line's; an exception is the unit's
// deliberate answer (so it is never retried); kIo means the port itself is gone.
enum class BusErrorKind { kTimeout, kCrc, kBadFrame, kException, kIo };
const char* to_string(BusErrorKind k);

class BusError : public std::runtime_error {
public:
    BusError(BusErrorKind kind, int unit, int exception_code, const std::string& what)
        : std::runtime_error(what), kind_(kind), unit_(unit), exception_code_(exception_code) {}
    BusErrorKind kind() const { return kind_; }
    int unit() const { return unit_; }
    int exception_code() const { return exception_code_; }  // Modbus exception (1..11) for kException, else 0

private:
    BusErrorKind kind_;
    int unit_;
    int exception_code_;
};

// Counters of the line since it was opened; BusHealth reports them.
struct LineStats {
    uint64_t requests = 0;    // requests put on the wire, retries included (broadcasts too)
    uint64_t timeouts = 0;    // requests without an answer
    uint64_t crc_errors = 0;  // answers with a bad CRC
    uint64_t bad_frames = 0;  // answers from the wrong unit, of the wrong length, ...
    uint64_t exceptions = 0;  // exception answers
    uint64_t retries = 0;     // requests repeated after a line error
    uint64_t failures = 0;    // calls that failed after their retries
};

struct RtuLineOptions {
    std::string path;  // serial device or the feeder-sitl pty link
    int baud = 115200;
    std::chrono::milliseconds response_timeout{100};
    // silence inside an answer that ends it; generous against USB adapters' latency
    std::chrono::milliseconds byte_timeout{20};
    int retries = 2;  // repeats after a timeout / CRC error (exceptions are not repeated)
    // pause after a broadcast: the units act on it without answering (Modbus serial line spec)
    std::chrono::milliseconds broadcast_turnaround{20};
};

// Owns the modbus_t of one line. Not thread-safe by design: the line's thread is its only user,
// so requests on the half-duplex line can never interleave.
class RtuLine {
public:
    explicit RtuLine(RtuLineOptions opt);  // opens the port; BusError(kIo) when it cannot
    ~RtuLine();
    RtuLine(const RtuLine&) = delete;
    RtuLine& operator=(const RtuLine&) = delete;

    // FC 0x04 / 0x03 of n words into out; FC 0x10 of n words; FC 0x06 of one word.
    // retries < 0: the line's default. Throws BusError.
    void read_input(int unit, uint16_t addr, uint16_t n, uint16_t* out, int retries = -1);
    void read_holding(int unit, uint16_t addr, uint16_t n, uint16_t* out, int retries = -1);
    void write_multiple(int unit, uint16_t addr, uint16_t n, const uint16_t* values, int retries = -1);
    void write_single(int unit, uint16_t addr, uint16_t value, int retries = -1);

    // Address 0: sent raw and not waited for. libmodbus 3.1.6 waits for an answer to a broadcast
    // write and reports a timeout (upstream PR #467 is not merged), so it is framed by hand.
    void broadcast_single(uint16_t addr, uint16_t value);
    void broadcast_multiple(uint16_t addr, uint16_t n, const uint16_t* values);

    const LineStats& stats() const { return stats_; }
    const RtuLineOptions& options() const { return opt_; }
    // The reply timeout of the next requests (the options' again with response_timeout()): an
    // update's begin, blocks and commit erase and program flash while the unit answers (up to
    // ~76 ms a page on the F103, docs/firmware-update.md), longer than a poll's 100 ms allows for.
    void set_response_timeout(std::chrono::milliseconds t);

private:
    template <class F>
    void transact(int unit, const char* what, int retries, F&& f);
    void open();
    void close();
    void send_raw(const uint8_t* pdu_with_addr, int len);

    RtuLineOptions opt_;
    _modbus* ctx_ = nullptr;
    LineStats stats_;
};

}  // namespace feeder::bus
