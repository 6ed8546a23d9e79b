// One dispenser on a line: identify, live state, dose command, journal, stop; broadcasts of the line.
#pragma once
#include <cstdint>
#include <optional>
#include <string>

#include "feeder/bus/rtu_line.hpp"
#include "feeder/proto/codec.hpp"

namespace feeder::bus {

const char* to_string(proto::IdentifyCheck c);
const char* start_result_name(uint16_t r);
const char* dose_status_name(uint16_t s);

// A block the unit answered with values the codec refuses: the unit is not speaking our map.
class DecodeError : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

// Thrown by send_dose() for a unit whose identify did not match: it is never dosed.
class IncompatibleUnit : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

// One window read of the journal (select, status and entry in ONE FC 0x03: the same instant).
struct JournalRead {
    uint16_t select = 0;
    proto::JournalStatus status;
    proto::JournalEntry entry;  // entry.sequence == 0: empty slot
};

// Result of looking a dose id up in the journal.
struct JournalLookup {
    std::optional<proto::JournalEntry> entry;  // found
    bool complete = false;                     // not found, and every entry newer than `after_sequence` was seen
    proto::JournalStatus status;
};

class UnitClient {
public:
    enum class Compat { kUnknown, kCompatible, kIncompatible };

    UnitClient(RtuLine& line, int address) : line_(line), address_(address) {}
    int address() const { return address_; }
    Compat compat() const { return compat_; }
    proto::IdentifyCheck identify_check() const { return check_; }
    // the protocol version matches: live state can still be read from an incompatible unit
    bool protocol_matches() const { return protocol_ok_; }

    // Reads identify and checks it (vendor, model, protocol version, schema hash against the
    // generated kSchemaHash, unit id); a mismatch marks the unit incompatible.
    proto::Identify read_identify();
    proto::LiveState read_live_state();
    // One FC 0x10 of the whole dose_command block, then the dose_result read.
    proto::DoseResult send_dose(uint32_t dose_id, int32_t target_mg, uint16_t controller, uint16_t flags = 0);
    proto::DoseResult read_dose_result();
    JournalRead read_journal(uint16_t index);
    // Scans the journal newest first for dose_id. `after_sequence`: the journal sequence seen
    // before the dose was sent; an absent id is only proven absent if every entry newer than it
    // is still in the journal.
    JournalLookup find_in_journal(uint32_t dose_id, uint32_t after_sequence);
    void stop();  // unit_command stop: this unit only, answered

private:
    RtuLine& line_;
    int address_;
    Compat compat_ = Compat::kUnknown;
    proto::IdentifyCheck check_ = proto::IdentifyCheck::kOk;
    bool protocol_ok_ = false;
};

// Address 0, never answered: stop every unit; time sync (Unix seconds).
void broadcast_stop_all(RtuLine& line);
void broadcast_time(RtuLine& line, uint32_t unix_s);

}  // namespace feeder::bus
