// Flash journal over a RAM fake: read-back, newest wins, even wear, torn writes, cut page switches, deferred erases, and the dose store's entry records cut at every flash operation of a sequence of events.
#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <vector>

#include "feeder/board/flash_journal.hpp"
#include "feeder/board/ram_flash.hpp"

using feeder::Journal;
using feeder::JournalEntry;
using feeder::board::DoseEntryRecord;
using feeder::board::FlashJournal;
using feeder::board::FlashJournalStore;
using feeder::board::RamFlash;
using feeder::board::RecordType;
using Status = FlashJournal::Status;

namespace {

// Sizes like the real ones: calibration, the configuration (header and 171 words), the
// learned after-flow, a dose entry.
constexpr uint8_t kCal = 1, kCfg = 2, kLearned = 5, kEntry = 16;
size_t size_of(uint8_t type) {
    return type == kCal ? 48 : type == kCfg ? 350 : type == kLearned ? 20 : sizeof(DoseEntryRecord);
}

// Distinct contents per type and version, so a stale or mixed-up record shows.
std::vector<uint8_t> payload(uint8_t type, uint32_t version) {
    std::vector<uint8_t> v(size_of(type));
    for (size_t i = 0; i < v.size(); ++i) v[i] = static_cast<uint8_t>(version * 31u + i * 7u + type * 101u);
    return v;
}

std::vector<uint8_t> read_back(const FlashJournal& j, uint8_t type) {
    std::vector<uint8_t> buf(FlashJournal::kMaxPayloadBytes);
    const int32_t n = j.read(type, buf.data(), static_cast<uint16_t>(buf.size()));
    if (n < 0) return {};
    buf.resize(static_cast<size_t>(n));
    return buf;
}

Status put(FlashJournal& j, uint8_t type, const std::vector<uint8_t>& p) {
    return j.write(type, p.data(), static_cast<uint16_t>(p.size()));
}

}  // namespace

TEST(BoardFlashJournal, WritesAndReadsBackAcrossRemount) {
    auto flash = std::make_unique<RamFlash<4>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    EXPECT_FALSE(j.has(kCal));
    EXPECT_EQ(read_back(j, kCal).size(), 0u);
    for (uint8_t t : {kCal, kCfg, kLearned, kEntry, static_cast<uint8_t>(kEntry + 15)})
        ASSERT_EQ(put(j, t, payload(t, 1)), Status::kOk);
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    for (uint8_t t : {kCal, kCfg, kLearned, kEntry, static_cast<uint8_t>(kEntry + 15)})
        EXPECT_EQ(read_back(again, t), payload(t, 1));
    EXPECT_EQ(flash->violations(), 0u);
}

TEST(BoardFlashJournal, RejectsBadArguments) {
    auto flash = std::make_unique<RamFlash<2>>();
    FlashJournal j;
    uint8_t b[4] = {};
    EXPECT_EQ(j.write(1, b, 4), Status::kNotMounted);
    EXPECT_EQ(j.maintain(), Status::kNotMounted);
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    EXPECT_EQ(j.write(0, b, 4), Status::kBadType);
    EXPECT_EQ(j.write(FlashJournal::kMaxTypes + 1, b, 4), Status::kBadType);
    // the retired whole-journal record is never written again
    EXPECT_EQ(j.write(RecordType::kDoseJournal, b, 4), Status::kBadType);
    static uint8_t big[FlashJournal::kMaxPayloadBytes + 1];
    EXPECT_EQ(j.write(1, big, sizeof big), Status::kTooLarge);
    EXPECT_EQ(j.write(1, big, 8, big, FlashJournal::kMaxPayloadBytes - 7), Status::kTooLarge);
    EXPECT_EQ(j.write(1, big, FlashJournal::kMaxPayloadBytes), Status::kOk);
    uint8_t small[8];
    EXPECT_EQ(j.read(1, small, sizeof small), -1);  // does not fit the caller's buffer
}

// A record in two pieces reads back as one, and is the same bytes as a one-piece write.
TEST(BoardFlashJournal, ATwoPieceRecordIsOneRecord) {
    auto flash = std::make_unique<RamFlash<2>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    const auto p = payload(kCfg, 4);
    ASSERT_EQ(j.write(kCfg, p.data(), 8, p.data() + 8, static_cast<uint16_t>(p.size() - 8)), Status::kOk);
    ASSERT_EQ(j.write(kCal, p.data(), 3, p.data() + 3, 0), Status::kOk);  // an odd head, no body
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(again, kCfg), p);
    EXPECT_EQ(read_back(again, kCal), std::vector<uint8_t>(p.begin(), p.begin() + 3));
}

TEST(BoardFlashJournal, NewestWins) {
    auto flash = std::make_unique<RamFlash<3>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    for (uint32_t v = 0; v < 300; ++v) {
        const uint8_t t = v % 2 == 0 ? kCal : kCfg;
        ASSERT_EQ(put(j, t, payload(t, v)), Status::kOk) << v;
        if (v % 37 == 0) {
            ASSERT_EQ(j.mount(*flash), Status::kOk);
        }
    }
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(again, kCal), payload(kCal, 298));
    EXPECT_EQ(read_back(again, kCfg), payload(kCfg, 299));
    EXPECT_EQ(flash->violations(), 0u);
}

TEST(BoardFlashJournal, WearSpreadsEvenlyOverPages) {
    auto flash = std::make_unique<RamFlash<8>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    const auto cfg = payload(kCfg, 0);
    ASSERT_EQ(put(j, kCfg, cfg), Status::kOk);
    for (uint32_t v = 0; v < 6000; ++v) {
        const uint8_t t = (v % 3 == 0) ? kCal : static_cast<uint8_t>(kEntry + v % 16);
        ASSERT_EQ(put(j, t, payload(t, v)), Status::kOk) << v;
        if (v % 5 == 0) {
            ASSERT_EQ(j.maintain(), Status::kOk);
        }
    }
    uint32_t lo = ~0u, hi = 0;
    for (uint16_t p = 0; p < 8; ++p) {
        lo = std::min(lo, flash->erase_count(p));
        hi = std::max(hi, flash->erase_count(p));
    }
    EXPECT_GT(lo, 25u);
    EXPECT_LE(hi - lo, 1u);
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(again, kCfg), cfg);  // written once, carried forward on every trip
    EXPECT_EQ(read_back(again, static_cast<uint8_t>(kEntry + 5999 % 16)),
              payload(static_cast<uint8_t>(kEntry + 5999 % 16), 5999));
    EXPECT_EQ(flash->violations(), 0u);
}

// A page switch programs only: the erase of the page whose records went forward waits for
// maintain() (or for the next switch, which then does it inline, or for a reboot).
TEST(BoardFlashJournal, APageSwitchLeavesItsEraseToMaintain) {
    auto flash = std::make_unique<RamFlash<4>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    auto erases = [&] {
        uint32_t n = 0;
        for (uint16_t p = 0; p < 4; ++p) n += flash->erase_count(p);
        return n;
    };
    ASSERT_EQ(put(j, kCfg, payload(kCfg, 1)), Status::kOk);
    uint32_t v = 0, switches = 0;
    // twice around the ring, with maintain() after every write: no write erases
    while (switches < 8) {
        const int16_t head = j.head_page();
        const uint32_t before = erases();
        ASSERT_EQ(put(j, static_cast<uint8_t>(kEntry + v % 16), payload(kEntry, v)), Status::kOk);
        ASSERT_EQ(erases(), before) << "write " << v;
        if (j.head_page() != head) {
            ++switches;
            // once the ring is full, the page after the new head holds only what went forward
            if (switches >= 3) {
                EXPECT_TRUE(j.erase_pending());
            }
        }
        if (j.erase_pending()) {
            ASSERT_EQ(j.maintain(), Status::kOk);
            EXPECT_EQ(erases(), before + 1);
            EXPECT_FALSE(j.erase_pending());
        }
        ++v;
    }
    // without maintain(): the switch after the next erases inline
    const uint32_t before = erases();
    int16_t head = j.head_page();
    int inline_switches = 0;
    for (; inline_switches < 2; ++v) {
        ASSERT_EQ(put(j, static_cast<uint8_t>(kEntry + v % 16), payload(kEntry, v)), Status::kOk);
        if (j.head_page() != head) ++inline_switches, head = j.head_page();
    }
    EXPECT_EQ(erases(), before + 1) << "the first switch found its page erased, the second did not";
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    EXPECT_TRUE(again.erase_pending()) << "mount erases nothing that waits for maintain()";
    ASSERT_EQ(again.maintain(), Status::kOk);
    EXPECT_FALSE(again.erase_pending());
    EXPECT_EQ(read_back(again, kCfg), payload(kCfg, 1));
    --v;
    EXPECT_EQ(read_back(again, static_cast<uint8_t>(kEntry + v % 16)), payload(kEntry, v));
    EXPECT_EQ(flash->violations(), 0u);
}

// Every write of a mixed sequence (and every maintain() between them) is cut at every one of
// its flash operations (half-word programs and erases, page switches and copies forward
// included). After the reboot each type holds its latest committed value; the written type
// holds the old value or the new one, the new one from some cut on and at every later cut,
// and always when write() said kOk; and the journal keeps working.
TEST(BoardFlashJournal, PowerCutAtEveryStepNeverLosesTheLatestRecord) {
    using Flash = RamFlash<4>;
    auto flash = std::make_unique<Flash>();
    auto trial = std::make_unique<Flash>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    std::map<uint8_t, std::vector<uint8_t>> latest;
    int switches = 0, switches_with_copies = 0, cuts = 0;
    for (uint32_t v = 0; v < 90; ++v) {
        const uint8_t t = (v % 11 == 3) ? kCfg : (v % 5 == 0 ? kCal : static_cast<uint8_t>(kEntry + v % 16));
        const auto p = payload(t, v);
        const bool do_maintain = v % 4 == 1;  // some switches find their page erased, some do not
        *trial = *flash;
        FlashJournal dry;
        ASSERT_EQ(dry.mount(*trial), Status::kOk);
        const int16_t head_before = dry.head_page();
        const uint32_t ops0 = trial->ops();
        ASSERT_EQ(put(dry, t, p), Status::kOk);
        if (do_maintain) {
            ASSERT_EQ(dry.maintain(), Status::kOk);
        }
        const uint32_t total = trial->ops() - ops0;
        if (dry.head_page() != head_before) {
            ++switches;
            if (total > 40) ++switches_with_copies;
        }
        bool committed_seen = false;
        for (uint32_t k = 0; k <= total; ++k) {
            *trial = *flash;
            FlashJournal cut;
            ASSERT_EQ(cut.mount(*trial), Status::kOk);
            trial->power_cut_after(k);
            const Status st = put(cut, t, p);
            if (st == Status::kOk && do_maintain) (void)cut.maintain();
            trial->restore_power();
            ++cuts;
            FlashJournal boot;
            ASSERT_EQ(boot.mount(*trial), Status::kOk) << "v " << v << " k " << k;
            for (const auto& [type, want] : latest) {
                if (type == t) continue;
                ASSERT_EQ(read_back(boot, type), want) << "type " << int(type) << " v " << v << " k " << k;
            }
            const auto got = read_back(boot, t);
            if (got == p) {
                committed_seen = true;
            } else {
                ASSERT_FALSE(committed_seen) << "the new value came and went: v " << v << " k " << k;
                ASSERT_NE(st, Status::kOk) << "kOk and not kept: v " << v << " k " << k;
                if (latest.count(t)) {
                    ASSERT_EQ(got, latest[t]) << "v " << v << " k " << k;
                } else {
                    ASSERT_TRUE(got.empty()) << "v " << v << " k " << k;
                }
            }
            // Still a working journal after the recovery.
            const auto next = payload(kLearned, 1000 + v);
            ASSERT_EQ(put(boot, kLearned, next), Status::kOk) << "v " << v << " k " << k;
            ASSERT_EQ(read_back(boot, kLearned), next);
            ASSERT_EQ(trial->violations(), 0u);
        }
        EXPECT_TRUE(committed_seen) << "v " << v;
        ASSERT_EQ(put(j, t, p), Status::kOk);
        if (do_maintain) {
            ASSERT_EQ(j.maintain(), Status::kOk);
        }
        latest[t] = p;
    }
    EXPECT_GE(switches, 6);
    EXPECT_GT(switches_with_copies, 3);  // the cuts did hit copies forward, not only erases
    EXPECT_GT(cuts, 2000);
}

// A second power cut while mount() finishes an interrupted page switch loses nothing either.
TEST(BoardFlashJournal, PowerCutDuringRecoveryIsRecoveredToo) {
    using Flash = RamFlash<3>;
    auto flash = std::make_unique<Flash>();
    auto trial = std::make_unique<Flash>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    const auto cfg = payload(kCfg, 0);
    ASSERT_EQ(put(j, kCfg, cfg), Status::kOk);
    // Fill until the next entry needs a switch whose copies forward include the config.
    uint32_t v = 0;
    while (true) {
        *trial = *flash;
        FlashJournal dry;
        ASSERT_EQ(dry.mount(*trial), Status::kOk);
        const int16_t h = dry.head_page();
        ASSERT_EQ(put(dry, kEntry, payload(kEntry, v)), Status::kOk);
        if (dry.head_page() != h && dry.head_page() == 2) break;
        ASSERT_EQ(put(j, kEntry, payload(kEntry, v)), Status::kOk);
        ++v;
    }
    const auto p = payload(kEntry, v);
    for (uint32_t k = 0; k < 260; k += 3) {
        for (uint32_t k2 = 0; k2 < 200; k2 += 7) {
            *trial = *flash;
            FlashJournal a;
            ASSERT_EQ(a.mount(*trial), Status::kOk);
            trial->power_cut_after(k);
            const bool ok = put(a, kEntry, p) == Status::kOk;
            trial->restore_power();
            trial->power_cut_after(k2);
            FlashJournal b;
            (void)b.mount(*trial);
            trial->restore_power();
            FlashJournal c;
            ASSERT_EQ(c.mount(*trial), Status::kOk);
            ASSERT_EQ(read_back(c, kCfg), cfg) << k << " " << k2;
            const auto got = read_back(c, kEntry);
            if (ok) {
                ASSERT_EQ(got, p) << k << " " << k2;
            } else {
                ASSERT_TRUE(got == p || got == payload(kEntry, v - 1)) << k << " " << k2;
            }
            ASSERT_EQ(trial->violations(), 0u);
        }
    }
}

TEST(BoardFlashJournal, StoreAdapterBacksTheDoseJournal) {
    auto flash = std::make_unique<RamFlash<4>>();
    FlashJournal fj;
    ASSERT_EQ(fj.mount(*flash), Status::kOk);
    FlashJournalStore store(fj);
    Journal j{};
    EXPECT_FALSE(store.load(j));  // nothing stored yet
    uint32_t entry_writes_without_a_switch = 0;
    for (uint32_t id = 1; id <= 40; ++id) {
        JournalEntry e{};
        e.dose_id = id;
        e.target_mg = static_cast<int32_t>(id * 1000);
        e.status = 1;
        JournalEntry& slot = j.append(e);
        ASSERT_TRUE(store.save(j, static_cast<int>(&slot - j.entries)));
        slot.delivered_mg = static_cast<int32_t>(id * 990);
        slot.tare_g = 0.25f * static_cast<float>(id);
        slot.status = 2;
        const uint32_t programs = flash->programs();
        const int16_t head = fj.head_page();
        ASSERT_TRUE(store.save(j, static_cast<int>(&slot - j.entries)));
        // one small record: header, sequence, the entry and its number, CRC; nothing else
        if (fj.head_page() == head) {
            EXPECT_EQ(flash->programs() - programs, (10 + sizeof(DoseEntryRecord)) / 2);
            ++entry_writes_without_a_switch;
        }
    }
    EXPECT_GT(entry_writes_without_a_switch, 30u);
    EXPECT_TRUE(store.save(j, -1));  // nothing changed: nothing written
    FlashJournal boot;
    ASSERT_EQ(boot.mount(*flash), Status::kOk);
    FlashJournalStore store2(boot);
    Journal got{};
    ASSERT_TRUE(store2.load(got));
    EXPECT_EQ(got.count, Journal::kCapacity);
    EXPECT_EQ(got.sequence, 40u);
    EXPECT_EQ(got.head, j.head);
    ASSERT_NE(got.recent(0), nullptr);
    EXPECT_EQ(got.recent(0)->dose_id, 40u);
    EXPECT_EQ(got.recent(0)->delivered_mg, 39600);
    EXPECT_EQ(got.recent(15)->dose_id, 25u);
    EXPECT_FLOAT_EQ(got.recent(0)->tare_g, 10.0f);
    EXPECT_EQ(got.recent(0)->status, 2);
    // An entry of another size is another firmware's layout: left out, not misread.
    uint8_t other[20] = {};
    ASSERT_EQ(boot.write(static_cast<uint8_t>(kEntry + 39 % 16), other, sizeof other), Status::kOk);
    ASSERT_TRUE(store2.load(got));
    EXPECT_EQ(got.sequence, 39u);
    EXPECT_EQ(got.recent(0)->dose_id, 39u);
}

// A young journal (fewer entries than the ring holds) comes back with its count.
TEST(BoardFlashJournal, StoreAdapterKeepsAYoungJournalsCount) {
    auto flash = std::make_unique<RamFlash<4>>();
    FlashJournal fj;
    ASSERT_EQ(fj.mount(*flash), Status::kOk);
    FlashJournalStore store(fj);
    Journal j{};
    for (uint32_t id = 7; id <= 9; ++id) {
        JournalEntry e{};
        e.dose_id = id;
        JournalEntry& slot = j.append(e);
        ASSERT_TRUE(store.save(j, static_cast<int>(&slot - j.entries)));
    }
    Journal got{};
    ASSERT_TRUE(store.load(got));
    EXPECT_EQ(got.count, 3);
    EXPECT_EQ(got.head, 3);
    EXPECT_EQ(got.recent(0)->dose_id, 9u);
    EXPECT_EQ(got.recent(2)->dose_id, 7u);
    EXPECT_EQ(got.recent(3), nullptr);
}

namespace {

// What the board keeps, as the dose store, the config and the learned record give it back.
struct Kept {
    Journal dose{};
    bool has_dose = false;
    std::vector<uint8_t> cfg, learned;
    bool operator==(const Kept& o) const {
        if (has_dose != o.has_dose || cfg != o.cfg || learned != o.learned) return false;
        if (!has_dose) return true;
        if (dose.head != o.dose.head || dose.count != o.dose.count || dose.sequence != o.dose.sequence) return false;
        for (int i = 0; i < Journal::kCapacity; ++i) {
            const JournalEntry &a = dose.entries[i], &b = o.dose.entries[i];
            if (a.dose_id != b.dose_id || a.target_mg != b.target_mg || a.delivered_mg != b.delivered_mg ||
                a.start_s != b.start_s || a.duration_ds != b.duration_ds || !(a.tare_g == b.tare_g) ||
                !(a.cycle_delivered_g == b.cycle_delivered_g) || a.status != b.status || a.fault != b.fault ||
                a.controller != b.controller || a.cycles != b.cycles)
                return false;
        }
        return true;
    }
};

Kept recover(const FlashJournal& fj) {
    Kept k;
    FlashJournalStore s(const_cast<FlashJournal&>(fj));
    k.has_dose = s.load(k.dose);
    k.cfg = read_back(fj, kCfg);
    k.learned = read_back(fj, kLearned);
    return k;
}

// One event of a unit's life, as the firmware writes it.
struct Event {
    enum Kind { kStart, kCheckpoint, kEnd, kCommit, kLearnedValue, kMaintain } kind;
    uint32_t n;
};

// Applies `e` to the RAM state `j` (the dose cycle's journal) and writes what changed.
bool apply(FlashJournal& fj, Journal& j, const Event& e) {
    FlashJournalStore s(fj);
    switch (e.kind) {
        case Event::kStart: {
            JournalEntry x{};
            x.dose_id = 100 + e.n;
            x.target_mg = static_cast<int32_t>(5000 + e.n);
            x.status = 1;
            JournalEntry& slot = j.append(x);
            return s.save(j, static_cast<int>(&slot - j.entries));
        }
        case Event::kCheckpoint:
        case Event::kEnd: {
            const int idx = (j.head + Journal::kCapacity - 1) % Journal::kCapacity;
            JournalEntry& slot = j.entries[idx];
            slot.cycles = static_cast<uint8_t>(slot.cycles + 1);
            slot.cycle_delivered_g = static_cast<float>(e.n) * 0.5f;
            if (e.kind == Event::kEnd) {
                slot.status = 2;
                slot.delivered_mg = slot.target_mg - 3;
            }
            return s.save(j, idx);
        }
        case Event::kCommit: {
            const auto p = payload(kCfg, e.n);
            return fj.write(kCfg, p.data(), 8, p.data() + 8, static_cast<uint16_t>(p.size() - 8)) == Status::kOk;
        }
        case Event::kLearnedValue: return put(fj, kLearned, payload(kLearned, e.n)) == Status::kOk;
        case Event::kMaintain: return fj.maintain() == Status::kOk;
    }
    return false;
}

}  // namespace

// A unit's life as the firmware writes it (commits, dose starts, checkpoints, ends, learned
// values, maintain() where the firmware calls it), cut at every flash operation of every
// event: after each reboot the recovered state is the one before the event or the one after
// it, never anything else, and the dose cycle's boot sees a running dose only as it was.
TEST(BoardFlashJournal, TheDoseStoreSurvivesAPowerCutAtEveryFlashOperationOfAUnitsLife) {
    using Flash = RamFlash<4>;
    auto flash = std::make_unique<Flash>();
    auto trial = std::make_unique<Flash>();
    FlashJournal fj;
    ASSERT_EQ(fj.mount(*flash), Status::kOk);
    std::vector<Event> life{{Event::kCommit, 1}};
    for (uint32_t d = 1; d <= 40; ++d) {
        life.push_back({Event::kStart, d});
        life.push_back({Event::kCheckpoint, d});
        if (d % 3 == 0) life.push_back({Event::kCheckpoint, d});
        life.push_back({Event::kEnd, d});
        life.push_back({Event::kLearnedValue, d});
        if (d % 2 == 0) life.push_back({Event::kMaintain, d});  // an idle reply after some doses
        if (d % 13 == 0) life.push_back({Event::kCommit, d});
    }
    Journal ram{};
    Kept before = recover(fj);
    uint32_t cuts = 0, erases = 0;
    for (size_t i = 0; i < life.size(); ++i) {
        const Event& e = life[i];
        // the clean run: the state after, and how many operations the event takes
        Journal ram_after = ram;
        *trial = *flash;
        FlashJournal dry;
        ASSERT_EQ(dry.mount(*trial), Status::kOk);
        const uint32_t ops0 = trial->ops();
        uint32_t erases0 = 0;
        for (uint16_t p = 0; p < 4; ++p) erases0 += trial->erase_count(p);
        ASSERT_TRUE(apply(dry, ram_after, e)) << "event " << i;
        const uint32_t total = trial->ops() - ops0;
        uint32_t erases1 = 0;
        for (uint16_t p = 0; p < 4; ++p) erases1 += trial->erase_count(p);
        const Kept after = recover(dry);
        for (uint32_t k = 0; k < total; ++k) {
            *trial = *flash;
            FlashJournal cut;
            ASSERT_EQ(cut.mount(*trial), Status::kOk);
            Journal scratch = ram;
            trial->power_cut_after(k);
            (void)apply(cut, scratch, e);
            trial->restore_power();
            ++cuts;
            FlashJournal boot;
            ASSERT_EQ(boot.mount(*trial), Status::kOk) << "event " << i << " cut " << k;
            const Kept got = recover(boot);
            ASSERT_TRUE(got == before || got == after) << "event " << i << " (kind " << e.kind << ") cut " << k;
            // and the unit carries on from there
            Journal next = got.has_dose ? got.dose : Journal{};
            ASSERT_TRUE(apply(boot, next, {Event::kStart, 999}));
            ASSERT_EQ(trial->violations(), 0u);
        }
        erases += erases1 - erases0;
        ASSERT_TRUE(apply(fj, ram, e));
        before = recover(fj);
        ASSERT_TRUE(before == after) << "event " << i;
    }
    EXPECT_GT(cuts, 3000u);
    EXPECT_GT(erases, 5u) << "the life must go around the ring";
    // the journal as the dose cycle left it
    Kept end = recover(fj);
    ASSERT_TRUE(end.has_dose);
    EXPECT_EQ(end.dose.sequence, 40u);
    EXPECT_EQ(end.dose.recent(0)->dose_id, 140u);
    EXPECT_EQ(end.dose.recent(0)->status, 2);
}

TEST(BoardFlashJournal, Crc32MatchesTheStandardCheckValue) {
    const uint8_t s[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    EXPECT_EQ(feeder::board::crc32_update(0, s, sizeof s), 0xCBF43926u);
    EXPECT_EQ(feeder::board::crc32_update(feeder::board::crc32_update(0, s, 4), s + 4, 5), 0xCBF43926u);
}

// A record cut after each of its half-words, cleanly or with the half-word in flight only
// partly programmed (any bits may stay erased, the length in its header too): the previous
// value comes back, and the next writes never program over a written cell.
TEST(BoardFlashJournal, TornWriteAtEveryHalfwordRecoversThePreviousValue) {
    using Flash = RamFlash<3>;
    auto flash = std::make_unique<Flash>();
    auto trial = std::make_unique<Flash>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    const auto a = payload(kCal, 1);
    const auto cfg = payload(kCfg, 1);
    ASSERT_EQ(put(j, kCal, a), Status::kOk);
    ASSERT_EQ(put(j, kCfg, cfg), Status::kOk);
    const auto b = payload(kCal, 2);
    const uint32_t halfwords = 5u + static_cast<uint32_t>(b.size() + 1) / 2u;
    const uint16_t masks[] = {0, 0x8000, 0x03FF, 0x0001, 0x0200, 0xA5A5, 0x5A5A, 0xFFFE};
    for (uint16_t mask : masks) {
        for (uint32_t k = 0; k < halfwords; ++k) {
            *trial = *flash;
            FlashJournal cut;
            ASSERT_EQ(cut.mount(*trial), Status::kOk);
            trial->tear_with(mask);
            trial->power_cut_after(k);
            EXPECT_NE(put(cut, kCal, b), Status::kOk);
            trial->restore_power();
            trial->tear_with(0);
            FlashJournal boot;
            ASSERT_EQ(boot.mount(*trial), Status::kOk);
            // The CRC's last half-word cut with only already-set bits left erased is complete:
            // then the record did commit.
            const auto got = read_back(boot, kCal);
            if (k + 1 == halfwords && got == b) {
                EXPECT_NE(mask, 0);
            } else {
                ASSERT_EQ(got, a) << "mask " << mask << " k " << k;
            }
            ASSERT_EQ(read_back(boot, kCfg), cfg) << "mask " << mask << " k " << k;
            // Enough writes afterwards to go around the ring: the torn space is never reused.
            for (uint32_t v = 0; v < 60; ++v) {
                ASSERT_EQ(put(boot, static_cast<uint8_t>(kEntry + v % 16), payload(kEntry, v)), Status::kOk)
                    << "mask " << mask << " k " << k << " v " << v;
            }
            ASSERT_EQ(put(boot, kCal, b), Status::kOk);
            FlashJournal again;
            ASSERT_EQ(again.mount(*trial), Status::kOk);
            EXPECT_EQ(read_back(again, kCal), b);
            EXPECT_EQ(read_back(again, kCfg), cfg);
            EXPECT_EQ(read_back(again, static_cast<uint8_t>(kEntry + 59 % 16)), payload(kEntry, 59));
            ASSERT_EQ(trial->violations(), 0u) << "mask " << mask << " k " << k;
        }
    }
}

// Cells that look free but are not (a stray written half-word after the last record, which
// no power cut makes but corruption could): the journal closes that page instead of
// programming over them, which the F103 would refuse.
TEST(BoardFlashJournal, NeverProgramsOverWrittenCells) {
    auto flash = std::make_unique<RamFlash<3>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    const auto a = payload(kCal, 1);
    const auto cfg = payload(kCfg, 1);
    ASSERT_EQ(put(j, kCfg, cfg), Status::kOk);
    ASSERT_EQ(put(j, kCal, a), Status::kOk);
    // Page 0: header 8, config 360, calibration 58; free from 426. A stray cell at 440.
    flash->raw()[440] = 0x00;
    FlashJournal boot;
    ASSERT_EQ(boot.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(boot, kCal), a);
    const auto b = payload(kCal, 2);
    ASSERT_EQ(put(boot, kCal, b), Status::kOk);
    EXPECT_EQ(flash->violations(), 0u);
    EXPECT_EQ(boot.head_page(), 1);  // page 0 was closed
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(again, kCal), b);
    EXPECT_EQ(read_back(again, kCfg), cfg);
}
