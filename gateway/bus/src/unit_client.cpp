// UnitClient: the register map's blocks read and written through the generated codec.
#include "feeder/bus/unit_client.hpp"

#include <string>

namespace feeder::bus {
namespace p = feeder::proto;

const char* to_string(p::IdentifyCheck c) {
    switch (c) {
        case p::IdentifyCheck::kOk: return "ok";
        case p::IdentifyCheck::kVendor: return "vendor";
        case p::IdentifyCheck::kModel: return "model";
        case p::IdentifyCheck::kProtocolVersion: return "protocol_version";
        case p::IdentifyCheck::kSchemaHash: return "schema_hash";
        case p::IdentifyCheck::kUnitId: return "unit_id";
    }
    return "?";
}

const char* start_result_name(uint16_t r) {
    switch (r) {
        case p::start_result::kAccepted: return "accepted";
        case p::start_result::kDuplicate: return "duplicate";
        case p::start_result::kBusy: return "busy";
        case p::start_result::kBadTarget: return "bad_target";
        case p::start_result::kFaulted: return "faulted";
        case p::start_result::kNotReady: return "not_ready";
    }
    return "?";
}

const char* dose_status_name(uint16_t s) {
    switch (s) {
        case p::dose_status::kNone: return "none";
        case p::dose_status::kRunning: return "running";
        case p::dose_status::kDelivered: return "delivered";
        case p::dose_status::kAborted: return "aborted";
        case p::dose_status::kFailed: return "failed";
    }
    return "?";
}

namespace {
void check(const p::CodecResult& r, int unit, const char* block) {
    if (!r)
        throw DecodeError(std::string("unit ") + std::to_string(unit) + ": " + block + " refused by the codec at " +
                          (r.field[0] ? r.field : "length"));
}
}  // namespace

p::Identify UnitClient::read_identify() {
    uint16_t w[p::kIdentifyWords];
    line_.read_input(address_, p::kIdentifyAddress, p::kIdentifyWords, w);
    p::Identify id;
    const p::CodecResult r = p::decode_identify(w, p::kIdentifyWords, id);
    // a unit of another vendor may not even fit our ranges: that too is "incompatible"
    if (!r) {
        compat_ = Compat::kIncompatible;
        check_ = p::IdentifyCheck::kVendor;
        protocol_ok_ = false;
        return id;
    }
    check_ = p::check_identify(id, static_cast<uint16_t>(address_));
    compat_ = check_ == p::IdentifyCheck::kOk ? Compat::kCompatible : Compat::kIncompatible;
    protocol_ok_ = id.vendor == p::kVendorId && id.protocol_version == p::kSchemaVersion;
    return id;
}

p::LiveState UnitClient::read_live_state() {
    uint16_t w[p::kLiveStateWords];
    line_.read_input(address_, p::kLiveStateAddress, p::kLiveStateWords, w);
    p::LiveState s;
    check(p::decode_live_state(w, p::kLiveStateWords, s), address_, "live_state");
    return s;
}

p::DoseResult UnitClient::read_dose_result() {
    uint16_t w[p::kDoseResultWords];
    line_.read_holding(address_, p::kDoseResultAddress, p::kDoseResultWords, w);
    p::DoseResult r;
    check(p::decode_dose_result(w, p::kDoseResultWords, r), address_, "dose_result");
    return r;
}

p::DoseResult UnitClient::send_dose(uint32_t dose_id, int32_t target_mg, uint16_t controller, uint16_t flags) {
    if (compat_ != Compat::kCompatible)
        throw IncompatibleUnit("unit " + std::to_string(address_) + " is not known compatible: no dose sent");
    p::DoseCommand c;
    c.dose_id = dose_id;
    c.target_mg = target_mg;
    c.controller = controller;
    c.flags = flags;
    uint16_t w[p::kDoseCommandWords];
    check(p::encode_dose_command(c, w, p::kDoseCommandWords), address_, "dose_command");
    // the whole atomic block in one FC 0x10; a repeat after a lost answer is answered
    // `duplicate` by the unit and does nothing, so the line may retry it
    line_.write_multiple(address_, p::kDoseCommandAddress, p::kDoseCommandWords, w);
    return read_dose_result();
}

JournalRead UnitClient::read_journal(uint16_t index) {
    line_.write_single(address_, p::kJournalSelectAddress, index);
    // select, status and entry are contiguous: one read gives them from one instant, so the
    // entry's sequence can be checked against the newest sequence and the select echoed
    constexpr uint16_t n = p::kJournalSelectWords + p::kJournalStatusWords + p::kJournalEntryWords;
    static_assert(p::kJournalStatusAddress == p::kJournalSelectAddress + p::kJournalSelectWords, "contiguous");
    static_assert(p::kJournalEntryAddress == p::kJournalStatusAddress + p::kJournalStatusWords, "contiguous");
    uint16_t w[n];
    line_.read_holding(address_, p::kJournalSelectAddress, n, w);
    JournalRead out;
    out.select = w[0];
    check(p::decode_journal_status(w + 1, p::kJournalStatusWords, out.status), address_, "journal_status");
    check(p::decode_journal_entry(w + 1 + p::kJournalStatusWords, p::kJournalEntryWords, out.entry), address_,
          "journal_entry");
    return out;
}

JournalLookup UnitClient::find_in_journal(uint32_t dose_id, uint32_t after_sequence) {
    JournalLookup out;
    for (int pass = 0; pass < 3; ++pass) {
        bool shifted = false;
        uint32_t newest = 0;
        uint16_t count = 1;  // known after the first read
        for (uint16_t i = 0; i < count; ++i) {
            const JournalRead r = read_journal(i);
            if (i == 0) {
                newest = r.status.newest_sequence;
                count = r.status.count;
                out.status = r.status;
                if (count == 0) break;
            }
            // a dose that ended between two reads shifts the window: start again
            if (r.select != i || r.status.newest_sequence != newest || r.entry.sequence != newest - i) {
                shifted = true;
                break;
            }
            if (r.entry.dose_id == dose_id) {
                out.entry = r.entry;
                return out;
            }
        }
        if (shifted) continue;
        // not found: proven absent when the oldest entry we hold is at most one past the
        // sequence seen before the send (so nothing after it has scrolled out), and the journal
        // did not go backwards (a wiped journal proves nothing)
        if (newest < after_sequence) {
            out.complete = false;
        } else if (count == 0) {
            out.complete = after_sequence == 0;
        } else {
            const uint32_t oldest = newest - count + 1;
            out.complete = oldest <= after_sequence + 1;
        }
        return out;
    }
    throw BusError(BusErrorKind::kBadFrame, address_, 0,
                   "unit " + std::to_string(address_) + ": journal kept shifting while read");
}

void UnitClient::stop() { line_.write_single(address_, p::kUnitControlAddress, p::unit_command::kStop); }

void broadcast_stop_all(RtuLine& line) {
    p::BroadcastStop b;
    uint16_t w[p::kBroadcastStopWords];
    (void)p::encode_broadcast_stop(b, w, p::kBroadcastStopWords);
    line.broadcast_single(p::kBroadcastStopAddress, w[0]);
}

void broadcast_time(RtuLine& line, uint32_t unix_s) {
    p::BroadcastTime b;
    b.time_s = unix_s;
    uint16_t w[p::kBroadcastTimeWords];
    if (!p::encode_broadcast_time(b, w, p::kBroadcastTimeWords)) return;  // clock before 2020: not synced
    line.broadcast_multiple(p::kBroadcastTimeAddress, p::kBroadcastTimeWords, w);
}

}  // namespace feeder::bus
