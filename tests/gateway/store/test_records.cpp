// Events (idempotent ack), audit (append-only), users, kv, observations and the state downsampler.
#include <map>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/store/json.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

TEST_F(StoreTest, EventAckIsIdempotentAndKeepsTheFirstAcker) {
    auto store = open();
    NewEvent alarm{kT0, Severity::kAlarm, "hopper_empty", "D1 hopper below 5 %", "P1", "D1", std::nullopt, {}};
    EventRecord e = store->add_event(alarm);
    EXPECT_TRUE(e.active);  // alarms start active
    EventRecord info = store->add_event({kT0, Severity::kInfo, "meal_done", "", "P1", {}, 7u, {}});
    EXPECT_FALSE(info.active);
    EXPECT_EQ(info.dose, 7u);

    AckResult a = store->ack_event(e.id, "ana", kT0 + 1000);
    EXPECT_TRUE(a.changed);
    EXPECT_EQ(a.event.acked_by, "ana");
    EXPECT_EQ(a.event.acked_at_ms, kT0 + 1000);
    EXPECT_FALSE(a.event.active);
    AckResult b = store->ack_event(e.id, "ben", kT0 + 2000);
    EXPECT_FALSE(b.changed);
    EXPECT_EQ(b.event.acked_by, "ana");
    EXPECT_EQ(b.event.acked_at_ms, kT0 + 1000);

    StoreError err = expect_store_error([&] { store->ack_event(999, "ana", kT0); });
    EXPECT_EQ(err.code(), ErrorCode::kNotFound);
    EXPECT_NE(std::string(err.what()).find("no event 999"), std::string::npos) << err.what();
}

TEST_F(StoreTest, EventsFilterByActiveAndClear) {
    auto store = open();
    auto w1 = store->add_event({kT0, Severity::kWarning, "low_do", "", "P1", {}, {}, {}});
    auto w2 = store->add_event({kT0 + 1, Severity::kWarning, "low_do", "", "P2", {}, {}, {}});
    store->add_event({kT0 + 2, Severity::kInfo, "note", "", "P1", {}, {}, {}});
    EventFilter active;
    active.active = true;
    EXPECT_EQ(store->list_events(active, 10).items.size(), 2u);
    EXPECT_TRUE(store->clear_event(w1.id, kT0 + 10));
    EXPECT_FALSE(store->clear_event(w1.id, kT0 + 20));
    auto left = store->list_events(active, 10).items;
    ASSERT_EQ(left.size(), 1u);
    EXPECT_EQ(left[0].id, w2.id);
    EventFilter p1;
    p1.pond = "P1";
    EXPECT_EQ(store->list_events(p1, 10).items.size(), 2u);
    EXPECT_EQ(store->get_event(w1.id)->cleared_at_ms, kT0 + 10);
}

TEST_F(StoreTest, AuditIsAppendOnly) {
    auto store = open();
    for (int i = 0; i < 3; ++i) store->append_audit({kT0 + i, "ana", "admin", "PATCH", "/farm", 200, "name", "", 0});
    auto page = store->list_audit({}, 2);
    ASSERT_EQ(page.items.size(), 2u);
    EXPECT_EQ(page.items[0].at_ms, kT0 + 2);
    EXPECT_EQ(store->list_audit({}, 2, *page.next_cursor).items.size(), 1u);
    store.reset();
    sql::Db db = sql::Db::open(tmp.file());
    EXPECT_THROW(db.exec("UPDATE audit SET status = 500"), StoreError);
    EXPECT_THROW(db.exec("DELETE FROM audit"), StoreError);
    EXPECT_EQ(db.query_int("SELECT count(*) FROM audit WHERE status = 200"), 3);
}

// Issue 17, risk: refused anonymous writes were audited at ~20 rows/s per address, kept forever. Rule: an
// attempt with coalesce_window_ms is counted into the row of the same user and address begun less than that
// long ago; others (another address, a named user, the next minute) make their own row.
TEST_F(StoreTest, AnonymousAuditFloodIsOneRowAMinutePerAddress) {
    auto store = open();
    auto anon = [](TimeMs at, const std::string& addr, const std::string& path = "/api/v1/doses") {
        NewAudit a{at, "(anonymous)", "viewer", "POST", path, 401, "refused: Unauthorized", addr};
        a.coalesce_window_ms = 60'000;
        return a;
    };
    // 20 a second for 3 minutes from one address, varying the path; 1 a second from a second address.
    for (TimeMs t = 0; t < 180'000; t += 50) store->append_audit(anon(kT0 + t, "10.0.0.9", "/p" + std::to_string(t)));
    for (TimeMs t = 0; t < 180'000; t += 1000) store->append_audit(anon(kT0 + t, "10.0.0.10"));
    // A named user's writes are never coalesced, even from the flooding address.
    for (int i = 0; i < 3; ++i)
        store->append_audit({kT0 + 1000 + i, "ana", "admin", "PATCH", "/api/v1/farm", 200, "x", "10.0.0.9", 0});
    const auto items = store->list_audit({}, 100).items;  // newest first
    std::map<std::string, std::vector<AuditRecord>> by;
    for (const auto& a : items) by[a.user + "@" + a.address].push_back(a);
    ASSERT_EQ(by["(anonymous)@10.0.0.9"].size(), 3u);
    ASSERT_EQ(by["(anonymous)@10.0.0.10"].size(), 3u);
    EXPECT_EQ(by["ana@10.0.0.9"].size(), 3u);
    const auto& flood = by["(anonymous)@10.0.0.9"];
    std::int64_t total = 0;
    for (const auto& a : flood) {
        total += a.repeats;
        EXPECT_EQ(a.repeats, 1200);  // 60 s at 20/s
        ASSERT_TRUE(a.last_at_ms);
        EXPECT_EQ(*a.last_at_ms - a.at_ms, 59'950);
    }
    EXPECT_EQ(total, 3600);               // every attempt is counted
    EXPECT_EQ(flood.back().path, "/p0");  // the oldest row keeps its first attempt's request
    EXPECT_EQ(flood.back().at_ms, kT0);
    EXPECT_EQ(by["ana@10.0.0.9"][0].repeats, 1);
    EXPECT_FALSE(by["ana@10.0.0.9"][0].last_at_ms);
}

// Rule: rows older than audit_retention_days go, pruned by append_audit at most once per audit_prune_period_ms;
// the triggers still refuse any other DELETE and any UPDATE but a repeat count growing.
TEST_F(StoreTest, AuditRowsOlderThanTheRetentionArePruned) {
    StoreOptions o;
    o.audit_retention_days = 10;
    o.audit_prune_period_ms = 3'600'000;
    constexpr TimeMs kDay_ms = 86'400'000;
    auto store = open(o);
    for (int day = 0; day < 30; ++day)
        store->append_audit(
            {kT0 + day * kDay_ms, "ana", "admin", "PATCH", "/farm", 200, "d" + std::to_string(day), "", 0});
    // Each append a day later pruned what was older than 10 days by then: days 19..29 are left.
    auto items = store->list_audit({}, 100).items;
    ASSERT_EQ(items.size(), 11u);
    EXPECT_EQ(items.back().summary, "d19");
    EXPECT_EQ(items.front().summary, "d29");
    // Pruning again at day 29 finds nothing more...
    EXPECT_EQ(store->prune_audit(kT0 + 29 * kDay_ms), 0u);
    // ...an explicit prune 5 days on takes days 19..23.
    EXPECT_EQ(store->prune_audit(kT0 + 34 * kDay_ms), 5u);
    EXPECT_EQ(store->list_audit({}, 100).items.size(), 6u);
    store.reset();
    sql::Db db = sql::Db::open(tmp.file());
    // Younger rows cannot be deleted, nor any column but the count changed, nor the count lowered.
    EXPECT_THROW(db.exec("DELETE FROM audit"), StoreError);
    EXPECT_THROW(db.exec("UPDATE audit SET status = 500"), StoreError);
    EXPECT_THROW(db.exec("UPDATE audit SET repeats = 0"), StoreError);
    db.exec("UPDATE audit SET repeats = repeats + 1");  // what coalescing does
    EXPECT_EQ(db.query_int("SELECT count(*) FROM audit"), 6);
    // A clock stepped back cannot lower the watermark: days 24..29 stay undeletable.
    {
        auto again = open(o);
        EXPECT_EQ(again->prune_audit(kT0), 0u);
    }
    EXPECT_THROW(db.exec("DELETE FROM audit WHERE summary = 'd24'"), StoreError);
}

TEST_F(StoreTest, UsersTokensAndTheLastAdmin) {
    auto store = open();
    store->add_user("root", "admin", "h-root", kT0);
    store->add_user("ana", "operator", "h-ana", kT0 + 1);
    EXPECT_EQ(expect_store_error([&] { store->add_user("ana", "viewer", "h-x", kT0); }).code(), ErrorCode::kConflict);
    EXPECT_EQ(expect_store_error([&] { store->add_user("bob", "viewer", "h-ana", kT0); }).code(), ErrorCode::kConflict);
    ASSERT_TRUE(store->user_by_token_hash("h-ana"));
    EXPECT_EQ(store->user_by_token_hash("h-ana")->name, "ana");

    EXPECT_TRUE(store->revoke_user("ana", kT0 + 5));
    EXPECT_FALSE(store->revoke_user("ana", kT0 + 6));
    EXPECT_FALSE(store->user_by_token_hash("h-ana"));
    EXPECT_EQ(store->get_user("ana")->revoked_at_ms, kT0 + 5);
    StoreError e = expect_store_error([&] { store->revoke_user("root", kT0); });
    EXPECT_EQ(e.code(), ErrorCode::kConflict);
    EXPECT_NE(std::string(e.what()).find("last admin"), std::string::npos) << e.what();

    // a revoked name may be given out again, with a new token
    store->add_user("ana", "viewer", "h-ana2", kT0 + 9);
    EXPECT_EQ(store->user_by_token_hash("h-ana2")->role, "viewer");
    EXPECT_FALSE(store->user_by_token_hash("h-ana"));

    for (const char* n : {"c", "d", "e"}) store->add_user(n, "viewer", std::string("h-") + n, kT0);
    std::vector<std::string> names;
    std::string cursor;
    do {
        auto p = store->list_users(2, cursor);
        for (auto& u : p.items) names.push_back(u.name);
        cursor = p.next_cursor.value_or("");
    } while (!cursor.empty());
    EXPECT_EQ(names, (std::vector<std::string>{"ana", "c", "d", "e", "root"}));
}

TEST_F(StoreTest, KvHoldsJsonDocuments) {
    auto store = open();
    EXPECT_FALSE(store->get_kv("farm"));
    store->put_kv("farm", R"({"name":"Farm A","ponds":[]})", kT0);
    store->put_kv("farm", R"({"name":"Farm B","ponds":[]})", kT0 + 5);
    auto kv = store->get_kv("farm");
    ASSERT_TRUE(kv);
    EXPECT_EQ(nlohmann::json::parse(kv->value_json)["name"], "Farm B");
    EXPECT_EQ(kv->updated_at_ms, kT0 + 5);
    StoreError e = expect_store_error([&] { store->put_kv("farm", "{oops", kT0); });
    EXPECT_EQ(e.code(), ErrorCode::kInvalid);
    EXPECT_EQ(nlohmann::json::parse(store->get_kv("farm")->value_json)["name"], "Farm B");
    EXPECT_TRUE(store->erase_kv("farm"));
    EXPECT_FALSE(store->erase_kv("farm"));
}

TEST_F(StoreTest, ObservationsAndSamplingsListWithFilters) {
    auto store = open();
    store->add_observation({"P1", std::string("P1-Z1"), "tray_leftover_pct", 12.5, kT0, "tray", "ana"});
    store->add_observation({"P1", std::nullopt, "do_mg_l", 4.2, kT0 + 1, "sonde", ""});
    store->add_observation({"P2", std::nullopt, "do_mg_l", 3.9, kT0 + 2, "sonde", ""});
    ObservationFilter f;
    f.kind = "do_mg_l";
    EXPECT_EQ(store->list_observations(f, 10).items.size(), 2u);
    f.pond = "P1";
    auto one = store->list_observations(f, 10).items;
    ASSERT_EQ(one.size(), 1u);
    EXPECT_DOUBLE_EQ(one[0].value, 4.2);
    EXPECT_FALSE(one[0].zone);
    nlohmann::json j = one[0];
    EXPECT_TRUE(j["zone"].is_null());
    EXPECT_EQ(j["at"], "2027-01-15T08:00:00.001Z");

    store->add_sampling({"P1", kT0, 100000, 2.0, "ana", "2027-01-15"});
    EXPECT_EQ(expect_store_error([&] {
                  store->add_sampling({"P1", kT0, 0, 2.0, "", "2027-01-15"});
              }).code(),
              ErrorCode::kInvalid);
    EXPECT_EQ(store->list_samplings(std::string("P1"), 10).items.size(), 1u);
}

TEST_F(StoreTest, StateSamplesKeepAtMostOnePerPeriodAndPrune) {
    StoreOptions o;
    o.state_sample_period_ms = 60'000;
    {
        auto store = open(o);
        int written = 0;
        // polled every 200 ms for 5 minutes: one row a minute
        for (TimeMs t = 0; t < 300'000; t += 200) written += store->maybe_record_state("D1", kT0 + t, 900.0, 0.0, true);
        EXPECT_EQ(written, 5);
        EXPECT_TRUE(store->maybe_record_state("D2", kT0, std::nullopt, std::nullopt, false));  // per dispenser
    }
    auto store = open(o);  // the memory is gone after a restart; the table still decides
    EXPECT_FALSE(store->maybe_record_state("D1", kT0 + 250'000, 1.0, 0.0, true));
    EXPECT_FALSE(store->maybe_record_state("D1", kT0 + 100'000, 1.0, 0.0, true));  // clock stepped back
    EXPECT_TRUE(store->maybe_record_state("D1", kT0 + 300'000, 1.0, 0.0, true));
    auto rows = store->list_state_samples("D1", 100).items;
    ASSERT_EQ(rows.size(), 6u);
    for (std::size_t i = 1; i < rows.size(); ++i) EXPECT_GE(rows[i - 1].at_ms - rows[i].at_ms, 60'000);
    EXPECT_EQ(store->prune_state_samples(kT0 + 120'000), 3u);  // D1 at 0 s and 60 s, D2 at 0 s
    EXPECT_EQ(store->list_state_samples("D1", 100).items.size(), 4u);
}

}  // namespace
}  // namespace feeder::store::test
