// Modbus RTU slave for the RS-485 line: CRC-16, inter-frame timing, PDU dispatch to a register bank.
#pragma once
#include <stddef.h>
#include <stdint.h>

namespace feeder {

// Exception codes of the Modbus application protocol (V1.1b3, section 7). A RegisterBank
// returns one of these, or kMbOk.
constexpr uint8_t kMbOk = 0;
constexpr uint8_t kMbIllegalFunction = 1;
constexpr uint8_t kMbIllegalDataAddress = 2;
constexpr uint8_t kMbIllegalDataValue = 3;
constexpr uint8_t kMbServerDeviceFailure = 4;
constexpr uint8_t kMbServerBusy = 6;

// Function codes this slave implements; everything else is answered with exception 1.
constexpr uint8_t kMbReadHolding = 0x03;
constexpr uint8_t kMbReadInput = 0x04;
constexpr uint8_t kMbWriteSingle = 0x06;
constexpr uint8_t kMbDiagnostics = 0x08;  // sub-function 0 (return query data) only
constexpr uint8_t kMbWriteMultiple = 0x10;

// Frame limits of the serial line spec (V1.02, 2.5.1): address + PDU (<= 253) + CRC.
constexpr size_t kMbMaxAduBytes = 256;
constexpr size_t kMbMaxPduBytes = 253;
constexpr uint16_t kMbMaxReadCount = 125;   // 0x7D: 250 data bytes fill the PDU
constexpr uint16_t kMbMaxWriteCount = 123;  // 0x7B: the request carries 246 data bytes
constexpr uint8_t kMbBroadcastAddress = 0;
constexpr uint8_t kMbMaxUnitAddress = 247;

// CRC-16/MODBUS (reflected poly 0xA001, init 0xFFFF, no final xor). On the wire the low
// byte goes first.
uint16_t modbus_crc16(const uint8_t* data, size_t len);

// What the slave reads and writes, implemented by the register map (generated table) so this
// layer knows no register. Counts arrive already checked against the function's limits and
// addr + count never passes 0x10000; the bank checks that the addresses exist and the values
// are acceptable. Returns kMbOk or an exception code. `out` holds `count` entries.
// A multi-register write should be all-or-nothing: a bank that rejects any register changes none.
class RegisterBank {
public:
    virtual uint8_t read_input(uint16_t addr, uint16_t count, uint16_t* out) = 0;
    virtual uint8_t read_holding(uint16_t addr, uint16_t count, uint16_t* out) = 0;
    // broadcast: the request went to address 0 and gets no reply, so a bank may choose to
    // refuse broadcast writes to registers where a silent failure matters.
    virtual uint8_t write_holding(uint16_t addr, uint16_t count, const uint16_t* values, bool broadcast) = 0;

protected:
    ~RegisterBank() = default;  // never deleted through this interface (no heap)
};

// One request PDU (function code + data, no address, no CRC) -> response PDU in `resp`.
// Returns the response length, 0 when nothing is to be sent (broadcast, or bad arguments).
// `resp_cap` must be at least kMbMaxPduBytes. Reads are not executed when broadcast (the spec
// allows broadcast for writes only). Uses about 250 bytes of stack for the register values.
size_t modbus_handle_pdu(const uint8_t* req, size_t req_len, bool broadcast, RegisterBank& bank, uint8_t* resp,
                         size_t resp_cap);

// Link statistics, exposed by the application as registers. 32-bit so a busy bus does not
// wrap them within hours; they wrap silently after that.
struct RtuCounters {
    uint32_t frames_ok = 0;     // good CRC, addressed to this unit or broadcast
    uint32_t frames_other = 0;  // good CRC, addressed to another unit (bus is alive)
    uint32_t crc_errors = 0;
    uint32_t framing_errors = 0;  // gap > t1.5 inside a frame, frame under 4 bytes, UART error
    uint32_t overruns = 0;        // frame longer than 256 bytes
    uint32_t broadcasts = 0;
    uint32_t exceptions_sent = 0;
    uint32_t responses_sent = 0;     // handed to the board with take_response()
    uint32_t responses_dropped = 0;  // not taken before the master started a new frame
    uint32_t tx_timeouts = 0;        // on_tx_complete() never came: DE forced off
};

// Slave side of the RTU line. The board feeds every received byte with the time it arrived
// (end of the character, e.g. taken in the RXNE interrupt) and calls poll() often, at least
// every few hundred microseconds at 115200 baud; frames are decoded and answered in poll(),
// never in on_byte(), so on_byte() stays cheap. Not reentrant: the board serialises the calls
// (queue the bytes in the ISR, feed them from the main loop before calling poll()).
class RtuSlave {
public:
    // unit_address 1..247, baud > 0, bank not null; anything else leaves the slave deaf and
    // returns false. Starts in the spec's initial state: a frame is only accepted after t3.5
    // of silence has been seen first (so a boot in the middle of a frame does not answer it).
    bool configure(uint8_t unit_address, uint32_t baud, RegisterBank* bank);

    // DE (driver enable) of the RS-485 transceiver: on in take_response(), before the first
    // byte is sent; off in on_tx_complete() (the board calls it on USART TC, when the last
    // stop bit has left the shift register, not on TXE).
    void set_tx_enable_hook(void (*hook)(bool on, void* ctx), void* ctx);

    void on_byte(uint8_t b, uint32_t now_us);
    // A parity, framing, noise or overrun error reported by the UART: the frame is lost.
    void on_rx_error(uint32_t now_us);
    void poll(uint32_t now_us);

    // A response ready to send: switches DE on and gives the bytes (valid until the next call
    // of on_tx_complete(), configure() or poll() after the watchdog). Returns false if none.
    bool take_response(const uint8_t*& data, size_t& len);
    void on_tx_complete();

    const RtuCounters& counters() const { return counters_; }
    void reset_counters() { counters_ = RtuCounters{}; }
    uint8_t unit_address() const { return unit_; }
    // Timing derived from the baud rate (serial line spec 2.5.1.1), in microseconds.
    uint32_t char_us() const { return char_us_; }
    uint32_t t15_us() const { return t15_us_; }
    uint32_t t35_us() const { return t35_us_; }
    bool transmitting() const { return tx_ == Tx::kActive; }
    // A frame is coming in, a reply is pending or going out, or the initial t3.5 is running:
    // the slave needs poll() soon, so the main loop must not sleep until the next tick.
    bool needs_poll() const { return rx_ == Rx::kReceiving || rx_ == Rx::kInit || tx_ != Tx::kNone; }

private:
    enum class Rx : uint8_t { kOff, kInit, kIdle, kReceiving };
    enum class Tx : uint8_t { kNone, kPending, kActive };

    void finish_frame();
    void start_frame(uint8_t b, uint32_t now_us);
    void set_de(bool on);

    RegisterBank* bank_ = nullptr;
    void (*de_hook_)(bool, void*) = nullptr;
    void* de_ctx_ = nullptr;
    RtuCounters counters_{};
    uint32_t char_us_ = 0;
    uint32_t t15_us_ = 0;
    uint32_t t35_us_ = 0;
    uint32_t last_rx_us_ = 0;   // arrival of the last byte (or start of the initial wait)
    uint32_t tx_start_us_ = 0;  // first poll() after take_response(), for the DE watchdog
    size_t rx_len_ = 0;
    size_t tx_len_ = 0;
    Rx rx_ = Rx::kOff;
    Tx tx_ = Tx::kNone;
    uint8_t unit_ = 0;
    bool timer_started_ = false;  // initial state: has any time reference been seen yet
    bool rx_bad_ = false;         // current frame already counted as lost; drop it at its end
    bool tx_timer_started_ = false;
    uint8_t rx_buf_[kMbMaxAduBytes] = {};
    uint8_t tx_buf_[kMbMaxAduBytes] = {};
};

}  // namespace feeder
