// Flash journal over a RAM fake: read-back, newest wins, even wear, torn writes, cut compactions.
#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <vector>

#include "feeder/board/flash_journal.hpp"
#include "feeder/board/ram_flash.hpp"

using feeder::board::FlashJournal;
using feeder::board::FlashJournalStore;
using feeder::board::RamFlash;
using feeder::board::RecordType;
using Status = FlashJournal::Status;

namespace {

// Distinct contents per type and version, so a stale or mixed-up record shows.
std::vector<uint8_t> payload(uint8_t type, uint32_t version, size_t n) {
    std::vector<uint8_t> v(n);
    for (size_t i = 0; i < n; ++i) v[i] = static_cast<uint8_t>(version * 31u + i * 7u + type * 101u);
    return v;
}

std::vector<uint8_t> read_back(const FlashJournal& j, uint8_t type) {
    std::vector<uint8_t> buf(FlashJournal::kMaxPayloadBytes);
    const int32_t n = j.read(type, buf.data(), static_cast<uint16_t>(buf.size()));
    if (n < 0) return {};
    buf.resize(static_cast<size_t>(n));
    return buf;
}

// Sizes like the real ones: calibration, configuration, the 520-byte dose journal.
constexpr size_t kSize[4] = {0, 48, 101, 520};

}  // namespace

TEST(BoardFlashJournal, WritesAndReadsBackAcrossRemount) {
    auto flash = std::make_unique<RamFlash<4>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    EXPECT_FALSE(j.has(1));
    EXPECT_EQ(read_back(j, 1).size(), 0u);
    for (uint8_t t = 1; t <= 3; ++t) {
        const auto p = payload(t, 1, kSize[t]);
        ASSERT_EQ(j.write(t, p.data(), static_cast<uint16_t>(p.size())), Status::kOk);
    }
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    for (uint8_t t = 1; t <= 3; ++t) EXPECT_EQ(read_back(again, t), payload(t, 1, kSize[t]));
    EXPECT_EQ(flash->violations(), 0u);
}

TEST(BoardFlashJournal, RejectsBadArguments) {
    auto flash = std::make_unique<RamFlash<2>>();
    FlashJournal j;
    uint8_t b[4] = {};
    EXPECT_EQ(j.write(1, b, 4), Status::kNotMounted);
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    EXPECT_EQ(j.write(0, b, 4), Status::kBadType);
    EXPECT_EQ(j.write(FlashJournal::kMaxTypes + 1, b, 4), Status::kBadType);
    static uint8_t big[FlashJournal::kMaxPayloadBytes + 1];
    EXPECT_EQ(j.write(1, big, sizeof big), Status::kTooLarge);
    EXPECT_EQ(j.write(1, big, FlashJournal::kMaxPayloadBytes), Status::kOk);
    uint8_t small[8];
    EXPECT_EQ(j.read(1, small, sizeof small), -1);  // does not fit the caller's buffer
}

TEST(BoardFlashJournal, NewestWins) {
    auto flash = std::make_unique<RamFlash<3>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    for (uint32_t v = 0; v < 300; ++v) {
        const uint8_t t = static_cast<uint8_t>(1 + v % 2);
        const auto p = payload(t, v, kSize[t]);
        ASSERT_EQ(j.write(t, p.data(), static_cast<uint16_t>(p.size())), Status::kOk) << v;
        if (v % 37 == 0) {
            ASSERT_EQ(j.mount(*flash), Status::kOk);
        }
    }
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(again, 1), payload(1, 298, kSize[1]));
    EXPECT_EQ(read_back(again, 2), payload(2, 299, kSize[2]));
    EXPECT_EQ(flash->violations(), 0u);
}

TEST(BoardFlashJournal, WearSpreadsEvenlyOverPages) {
    auto flash = std::make_unique<RamFlash<8>>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    const auto cfg = payload(2, 0, kSize[2]);
    ASSERT_EQ(j.write(2, cfg.data(), static_cast<uint16_t>(cfg.size())), Status::kOk);
    for (uint32_t v = 0; v < 3000; ++v) {
        const uint8_t t = (v % 3 == 0) ? 1 : 3;
        const auto p = payload(t, v, kSize[t]);
        ASSERT_EQ(j.write(t, p.data(), static_cast<uint16_t>(p.size())), Status::kOk) << v;
    }
    uint32_t lo = ~0u, hi = 0;
    for (uint16_t p = 0; p < 8; ++p) {
        lo = std::min(lo, flash->erase_count(p));
        hi = std::max(hi, flash->erase_count(p));
    }
    EXPECT_GT(lo, 100u);
    EXPECT_LE(hi - lo, 1u);
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(again, 2), cfg);  // written once, carried forward ~300 times
    EXPECT_EQ(read_back(again, 3), payload(3, 2999, kSize[3]));
    EXPECT_EQ(flash->violations(), 0u);
}

// Every write of a mixed sequence is cut at every one of its flash operations (half-word
// programs and erases, compactions included); after the reboot each type must hold its
// latest committed value, the written type the new one only once its CRC is complete, and
// the journal must keep working.
TEST(BoardFlashJournal, PowerCutAtEveryStepNeverLosesTheLatestRecord) {
    using Flash = RamFlash<4>;
    auto flash = std::make_unique<Flash>();
    auto trial = std::make_unique<Flash>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    std::map<uint8_t, std::vector<uint8_t>> latest;
    int switches = 0, compactions_with_copies = 0;
    for (uint32_t v = 0; v < 40; ++v) {
        const uint8_t t = (v % 7 == 3) ? 2 : (v % 2 == 0 ? 3 : 1);
        const auto p = payload(t, v, kSize[t]);
        const uint16_t n = static_cast<uint16_t>(p.size());
        // A clean run first, for the number of operations and whether the page switches.
        *trial = *flash;
        FlashJournal dry;
        ASSERT_EQ(dry.mount(*trial), Status::kOk);
        const int16_t head_before = dry.head_page();
        const uint32_t ops0 = trial->ops();
        ASSERT_EQ(dry.write(t, p.data(), n), Status::kOk);
        const uint32_t total = trial->ops() - ops0;
        const bool switched = dry.head_page() != head_before;
        const uint32_t record_ops = 5u + (n + 1u) / 2u;
        const uint32_t commit = switched ? 4u + record_ops : record_ops;
        if (switched) ++switches;
        if (switched && total > commit + 1) ++compactions_with_copies;
        for (uint32_t k = 0; k <= total; ++k) {
            *trial = *flash;
            FlashJournal cut;
            ASSERT_EQ(cut.mount(*trial), Status::kOk);
            trial->power_cut_after(k);
            const Status st = cut.write(t, p.data(), n);
            // kOk once the record is committed (what a reset reads back), even when the cut
            // then stops the compaction after it
            EXPECT_EQ(st == Status::kOk, k >= commit) << "v " << v << " k " << k;
            trial->restore_power();
            FlashJournal boot;
            ASSERT_EQ(boot.mount(*trial), Status::kOk) << "v " << v << " k " << k;
            for (const auto& [type, want] : latest) {
                if (type == t) continue;
                ASSERT_EQ(read_back(boot, type), want) << "type " << int(type) << " v " << v << " k " << k;
            }
            const auto got = read_back(boot, t);
            if (k >= commit) {
                ASSERT_EQ(got, p) << "v " << v << " k " << k;
            } else if (latest.count(t)) {
                ASSERT_EQ(got, latest[t]) << "v " << v << " k " << k;
            } else {
                ASSERT_TRUE(got.empty()) << "v " << v << " k " << k;
            }
            // Still a working journal after the recovery.
            const auto next = payload(1, 1000 + v, kSize[1]);
            ASSERT_EQ(boot.write(1, next.data(), static_cast<uint16_t>(next.size())), Status::kOk);
            ASSERT_EQ(read_back(boot, 1), next);
            ASSERT_EQ(trial->violations(), 0u);
        }
        ASSERT_EQ(j.write(t, p.data(), n), Status::kOk);
        latest[t] = p;
    }
    EXPECT_GT(switches, 10);
    EXPECT_GT(compactions_with_copies, 3);  // the cuts did hit copies forward, not only erases
}

// A second power cut while mount() finishes the interrupted compaction loses nothing either.
TEST(BoardFlashJournal, PowerCutDuringRecoveryIsRecoveredToo) {
    using Flash = RamFlash<3>;
    auto flash = std::make_unique<Flash>();
    auto trial = std::make_unique<Flash>();
    FlashJournal j;
    ASSERT_EQ(j.mount(*flash), Status::kOk);
    const auto cfg = payload(2, 0, kSize[2]);
    ASSERT_EQ(j.write(2, cfg.data(), static_cast<uint16_t>(cfg.size())), Status::kOk);
    std::vector<uint8_t> last3;
    // Fill until the next journal record needs the oldest page (which holds the config).
    for (uint32_t v = 1; v <= 2; ++v) {
        last3 = payload(3, v, kSize[3]);
        ASSERT_EQ(j.write(3, last3.data(), static_cast<uint16_t>(last3.size())), Status::kOk);
    }
    const auto p = payload(3, 9, kSize[3]);
    const uint32_t commit = 4u + 5u + 260u;
    for (uint32_t k = commit; k < commit + 80; ++k) {
        for (uint32_t k2 = 0; k2 < 70; k2 += 3) {
            *trial = *flash;
            FlashJournal a;
            ASSERT_EQ(a.mount(*trial), Status::kOk);
            trial->power_cut_after(k);
            (void)a.write(3, p.data(), static_cast<uint16_t>(p.size()));
            trial->restore_power();
            trial->power_cut_after(k2);
            FlashJournal b;
            (void)b.mount(*trial);
            trial->restore_power();
            FlashJournal c;
            ASSERT_EQ(c.mount(*trial), Status::kOk);
            ASSERT_EQ(read_back(c, 2), cfg) << k << " " << k2;
            ASSERT_EQ(read_back(c, 3), p) << k << " " << k2;
            ASSERT_EQ(trial->violations(), 0u);
        }
    }
}

TEST(BoardFlashJournal, StoreAdapterBacksTheDoseJournal) {
    auto flash = std::make_unique<RamFlash<4>>();
    FlashJournal fj;
    ASSERT_EQ(fj.mount(*flash), Status::kOk);
    FlashJournalStore store(fj);
    feeder::Journal j{};
    EXPECT_FALSE(store.load(j));  // nothing stored yet
    for (uint32_t id = 1; id <= 40; ++id) {
        feeder::JournalEntry e{};
        e.dose_id = id;
        e.target_mg = static_cast<int32_t>(id * 1000);
        e.delivered_mg = static_cast<int32_t>(id * 990);
        e.tare_g = 0.25f * static_cast<float>(id);
        e.status = 2;
        j.append(e);
        ASSERT_TRUE(store.save(j));
    }
    FlashJournal boot;
    ASSERT_EQ(boot.mount(*flash), Status::kOk);
    FlashJournalStore store2(boot);
    feeder::Journal got{};
    ASSERT_TRUE(store2.load(got));
    EXPECT_EQ(got.count, feeder::Journal::kCapacity);
    EXPECT_EQ(got.sequence, 40u);
    ASSERT_NE(got.recent(0), nullptr);
    EXPECT_EQ(got.recent(0)->dose_id, 40u);
    EXPECT_EQ(got.recent(0)->delivered_mg, 39600);
    EXPECT_EQ(got.recent(15)->dose_id, 25u);
    EXPECT_FLOAT_EQ(got.recent(0)->tare_g, 10.0f);
    // A record of another size is another firmware's layout: refused, not misread.
    uint8_t other[100] = {};
    ASSERT_EQ(boot.write(RecordType::kDoseJournal, other, sizeof other), Status::kOk);
    EXPECT_FALSE(store2.load(got));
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
    const auto a = payload(1, 1, kSize[1]);
    const auto cfg = payload(2, 1, kSize[2]);
    ASSERT_EQ(j.write(1, a.data(), static_cast<uint16_t>(a.size())), Status::kOk);
    ASSERT_EQ(j.write(2, cfg.data(), static_cast<uint16_t>(cfg.size())), Status::kOk);
    const auto b = payload(1, 2, kSize[1]);
    const uint32_t halfwords = 5u + static_cast<uint32_t>(b.size() + 1) / 2u;
    const uint16_t masks[] = {0, 0x8000, 0x03FF, 0x0001, 0x0200, 0xA5A5, 0x5A5A, 0xFFFE};
    for (uint16_t mask : masks) {
        for (uint32_t k = 0; k < halfwords; ++k) {
            *trial = *flash;
            FlashJournal cut;
            ASSERT_EQ(cut.mount(*trial), Status::kOk);
            trial->tear_with(mask);
            trial->power_cut_after(k);
            EXPECT_NE(cut.write(1, b.data(), static_cast<uint16_t>(b.size())), Status::kOk);
            trial->restore_power();
            trial->tear_with(0);
            FlashJournal boot;
            ASSERT_EQ(boot.mount(*trial), Status::kOk);
            // The CRC's last half-word cut with only already-set bits left erased is complete:
            // then the record did commit.
            const auto got = read_back(boot, 1);
            if (k + 1 == halfwords && got == b) {
                EXPECT_NE(mask, 0);
            } else {
                ASSERT_EQ(got, a) << "mask " << mask << " k " << k;
            }
            ASSERT_EQ(read_back(boot, 2), cfg) << "mask " << mask << " k " << k;
            // Enough writes afterwards to go around the ring: the torn space is never reused.
            for (uint32_t v = 0; v < 12; ++v) {
                const auto p = payload(3, v, kSize[3]);
                ASSERT_EQ(boot.write(3, p.data(), static_cast<uint16_t>(p.size())), Status::kOk)
                    << "mask " << mask << " k " << k << " v " << v;
            }
            ASSERT_EQ(boot.write(1, b.data(), static_cast<uint16_t>(b.size())), Status::kOk);
            FlashJournal again;
            ASSERT_EQ(again.mount(*trial), Status::kOk);
            EXPECT_EQ(read_back(again, 1), b);
            EXPECT_EQ(read_back(again, 2), cfg);
            EXPECT_EQ(read_back(again, 3), payload(3, 11, kSize[3]));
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
    const auto a = payload(1, 1, kSize[1]);
    const auto cfg = payload(2, 1, kSize[2]);
    ASSERT_EQ(j.write(2, cfg.data(), static_cast<uint16_t>(cfg.size())), Status::kOk);
    ASSERT_EQ(j.write(1, a.data(), static_cast<uint16_t>(a.size())), Status::kOk);
    // Page 0: header 8, config 112, calibration 58; free from 178. A stray cell at 190.
    flash->raw()[190] = 0x00;
    FlashJournal boot;
    ASSERT_EQ(boot.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(boot, 1), a);
    const auto b = payload(1, 2, kSize[1]);
    ASSERT_EQ(boot.write(1, b.data(), static_cast<uint16_t>(b.size())), Status::kOk);
    EXPECT_EQ(flash->violations(), 0u);
    EXPECT_EQ(boot.head_page(), 1);  // page 0 was closed
    FlashJournal again;
    ASSERT_EQ(again.mount(*flash), Status::kOk);
    EXPECT_EQ(read_back(again, 1), b);
    EXPECT_EQ(read_back(again, 2), cfg);
}
