// Crash consistency: a child writing doses is SIGKILLed at a random point; every row must be whole afterwards.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <map>
#include <random>
#include <thread>

#include "../kill_child.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

// What the child reports after each commit: dose id and the stage it reached.
struct Ack {
    std::uint32_t id;
    std::int32_t stage;  // 0 created, 1 sent, 2 running, 3 progress, 4 delivered
};

double target_of(std::int64_t i) { return 100.0 + static_cast<double>(i % 97); }

// The child's loop: the life of a dose, one transaction per step, reported after each commit.
[[noreturn]] void child(const std::string& path, int fd, int round) {
    try {
        auto store = Store::open(path);
        // The restart path: whatever the last child left unfinished is lost.
        for (const auto& d : store->unfinished_doses()) {
            store->complete_dose(d.id, {DoseStatus::kLost, std::nullopt, "restart", kT0, {}, {}});
        }
        auto ack = [&](std::uint32_t id, int stage) {
            Ack a{id, stage};
            if (write(fd, &a, sizeof a) != static_cast<ssize_t>(sizeof a)) _exit(4);
        };
        for (std::int64_t n = 0;; ++n) {
            const std::int64_t i = round * 1'000'000 + n;
            NewDose d = dose_template("D" + std::to_string(n % 3), target_of(i), kT0 + i);
            d.request_id = "crash-" + std::to_string(i);
            const auto id = store->create_dose(d).id;
            ack(id, 0);
            store->mark_sent(id, kT0 + i + 1);
            ack(id, 1);
            store->mark_running(id, kT0 + i + 2);
            ack(id, 2);
            store->update_progress(id, target_of(i) / 2);
            ack(id, 3);
            store->complete_dose(id, {DoseStatus::kDelivered, target_of(i) + 0.25, "", kT0 + i + 3, {}, {}});
            ack(id, 4);
            if (n % 7 == 0)
                store->add_event({kT0 + i, Severity::kInfo, "tick", "dose " + std::to_string(id), {}, {}, id, {}});
        }
    } catch (...) {
        _exit(3);
    }
}

// Checks one dose row against the rules of its status; returns "" when it is whole.
std::string check_row(const DoseRecord& d) {
    if (!d.request_id || d.request_id->rfind("crash-", 0) != 0) return "request_id";
    const std::int64_t i = std::stoll(d.request_id->substr(6));
    if (d.target_g != target_of(i)) return "target_g";
    if (d.created_at_ms != kT0 + i) return "created_at";
    if (d.dispenser.empty() || d.local_day != "2027-01-15") return "dispenser/local_day";
    switch (d.status) {
        case DoseStatus::kPending:
            if (d.sent_at_ms || d.started_at_ms || d.finished_at_ms || d.delivered_g) return "pending has later fields";
            break;
        case DoseStatus::kSent:
            if (d.sent_at_ms != kT0 + i + 1 || d.started_at_ms || d.delivered_g) return "sent";
            break;
        case DoseStatus::kRunning:
            if (d.started_at_ms != kT0 + i + 2 || d.finished_at_ms) return "running";
            if (d.delivered_g && *d.delivered_g != target_of(i) / 2) return "running delivered_g";
            break;
        case DoseStatus::kDelivered:
            if (!d.delivered_g || *d.delivered_g != target_of(i) + 0.25) return "delivered_g";
            if (!d.error_g || std::fabs(*d.error_g - 0.25) > 1e-9) return "error_g";
            if (d.finished_at_ms != kT0 + i + 3 || !d.started_at_ms || !d.sent_at_ms) return "delivered times";
            break;
        case DoseStatus::kLost:
            if (d.finished_at_ms != kT0 || d.fault != "restart") return "lost";
            break;
        default: return std::string("unexpected status ") + to_string(d.status);
    }
    return "";
}

TEST_F(StoreTest, SigkilledWriterLeavesOnlyWholeRows) {
    std::random_device rd;
    const unsigned seed = rd();
    SCOPED_TRACE("seed " + std::to_string(seed));
    std::mt19937 rng(seed);
    std::map<std::uint32_t, int> acked;  // highest stage the children saw committed, per dose
    for (int round = 0; round < 4; ++round) {
        SCOPED_TRACE("round " + std::to_string(round));
        // killed at a random point after its first acknowledgement
        ASSERT_TRUE(feeder::test::kill_child_after<Ack>(
            1, std::chrono::microseconds(std::uniform_int_distribution<int>(0, 250'000)(rng)),
            [&](int fd) { child(tmp.file(), fd, round); },
            [&](const Ack& a) { acked[a.id] = std::max(acked[a.id], a.stage); }));

        auto store = open();
        ASSERT_EQ(store->integrity_check(), "ok");
        std::uint32_t expect_id = 0;
        std::size_t rows = 0;
        std::map<std::uint32_t, DoseRecord> found;
        std::string cursor;
        do {
            auto page = store->list_doses({}, 500, cursor);
            for (const auto& d : page.items) {
                EXPECT_EQ(check_row(d), "") << "dose " << d.id << " status " << to_string(d.status);
                found[d.id] = d;
                ++rows;
            }
            cursor = page.next_cursor.value_or("");
        } while (!cursor.empty());
        ASSERT_FALSE(found.empty());
        // ids 1..n without a gap: every create committed whole (a torn insert would leave a hole
        // or a row failing check_row)
        for (const auto& entry : found) EXPECT_EQ(entry.first, ++expect_id);
        // every commit a child saw is there, at least as far as it saw it
        for (const auto& [id, stage] : acked) {
            ASSERT_TRUE(found.count(id)) << "acked dose " << id << " missing";
            const DoseRecord& d = found[id];
            if (d.status == DoseStatus::kLost) continue;  // finished by a later round's restart path
            const int have = d.status == DoseStatus::kPending   ? 0
                             : d.status == DoseStatus::kSent    ? 1
                             : d.status == DoseStatus::kRunning ? (d.delivered_g ? 3 : 2)
                                                                : 4;
            EXPECT_GE(have, stage) << "dose " << id;
        }
        EXPECT_LE(store->unfinished_doses().size(), 1u);  // only the one in flight at the kill
        EXPECT_GT(rows, 0u);
    }
}

}  // namespace
}  // namespace feeder::store::test
