// Doses: lifecycle, idempotent and conflicting completion, ids never reused, request_id, paging, threads.
#include <algorithm>
#include <map>
#include <set>
#include <thread>

#include "feeder/store/json.hpp"
#include "feeder/store/migrations.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

TEST_F(StoreTest, DoseLifecycleFromPendingToDelivered) {
    auto store = open();
    DoseRecord d = store->create_dose(dose_template("D1", 250, kT0));
    EXPECT_EQ(d.id, 1u);
    EXPECT_EQ(d.status, DoseStatus::kPending);
    EXPECT_EQ(d.created_at_ms, kT0);
    EXPECT_FALSE(d.sent_at_ms);
    EXPECT_FALSE(d.delivered_g);

    EXPECT_TRUE(store->mark_sent(d.id, kT0 + 10));
    EXPECT_FALSE(store->mark_sent(d.id, kT0 + 20));  // a re-send keeps the first time
    EXPECT_EQ(store->get_dose(d.id)->sent_at_ms, kT0 + 10);
    EXPECT_TRUE(store->mark_running(d.id, kT0 + 100));
    EXPECT_FALSE(store->mark_running(d.id, kT0 + 200));
    EXPECT_TRUE(store->update_progress(d.id, 100));
    auto mid = store->get_dose(d.id);
    EXPECT_EQ(mid->status, DoseStatus::kRunning);
    EXPECT_EQ(mid->started_at_ms, kT0 + 100);
    EXPECT_DOUBLE_EQ(*mid->delivered_g, 100);
    EXPECT_DOUBLE_EQ(*mid->error_g, -150);

    Completion c = store->complete_dose(d.id, {DoseStatus::kDelivered, 249.5, "", kT0 + 5000, std::nullopt, {}});
    EXPECT_EQ(c.outcome, CompleteOutcome::kApplied);
    EXPECT_TRUE(c.changed());
    EXPECT_EQ(c.dose.status, DoseStatus::kDelivered);
    EXPECT_DOUBLE_EQ(*c.dose.delivered_g, 249.5);
    EXPECT_DOUBLE_EQ(*c.dose.error_g, -0.5);
    EXPECT_EQ(c.dose.finished_at_ms, kT0 + 5000);
    EXPECT_EQ(c.dose.started_at_ms, kT0 + 100);  // kept, not replaced by the result's

    // late reports after the end change nothing
    EXPECT_FALSE(store->mark_sent(d.id, kT0 + 6000));
    EXPECT_FALSE(store->mark_running(d.id, kT0 + 6000));
    EXPECT_FALSE(store->update_progress(d.id, 10));
    EXPECT_DOUBLE_EQ(*store->get_dose(d.id)->delivered_g, 249.5);
    EXPECT_TRUE(store->unfinished_doses().empty());
}

TEST_F(StoreTest, CompletingTwiceIsIdempotentAndAnotherResultIsRefused) {
    auto store = open();
    const auto id = store->create_dose(dose_template()).id;
    const DoseResult first{DoseStatus::kDelivered, 251.0, "", kT0 + 1000, kT0 + 10, {}};
    EXPECT_EQ(store->complete_dose(id, first).outcome, CompleteOutcome::kApplied);

    DoseResult again = first;
    again.finished_at_ms = kT0 + 9999;  // a re-report arrives later: still the same result
    Completion same = store->complete_dose(id, again);
    EXPECT_EQ(same.outcome, CompleteOutcome::kSameResult);
    EXPECT_FALSE(same.changed());
    EXPECT_EQ(same.dose.finished_at_ms, kT0 + 1000);
    EXPECT_TRUE(store->list_events({}, 10).items.empty());

    Completion other = store->complete_dose(id, {DoseStatus::kAborted, 30.0, "jam", kT0 + 2000, std::nullopt, {}});
    EXPECT_EQ(other.outcome, CompleteOutcome::kConflict);
    EXPECT_FALSE(other.changed());
    auto kept = store->get_dose(id);
    EXPECT_EQ(kept->status, DoseStatus::kDelivered);
    EXPECT_DOUBLE_EQ(*kept->delivered_g, 251.0);
    EXPECT_EQ(kept->fault, "");
    // reported durably: an active warning event naming the dose and both results
    auto events = store->list_events({}, 10).items;
    ASSERT_EQ(events.size(), 1u);
    EXPECT_EQ(events[0].kind, "dose_result_conflict");
    EXPECT_EQ(events[0].severity, Severity::kWarning);
    EXPECT_TRUE(events[0].active);
    EXPECT_EQ(events[0].dose, id);
    EXPECT_NE(events[0].text.find("aborted"), std::string::npos) << events[0].text;
    EXPECT_NE(events[0].text.find("kept delivered"), std::string::npos) << events[0].text;
}

TEST_F(StoreTest, LostDoseHasNoMassAndPendingCanBeCompletedDirectly) {
    auto store = open();
    const auto id = store->create_dose(dose_template()).id;
    Completion c = store->complete_dose(id, {DoseStatus::kLost, std::nullopt, "journal rolled over", kT0, {}, {}});
    EXPECT_EQ(c.outcome, CompleteOutcome::kApplied);
    EXPECT_FALSE(c.dose.delivered_g);
    EXPECT_FALSE(c.dose.error_g);
    EXPECT_EQ(store->complete_dose(id, {DoseStatus::kLost, std::nullopt, "journal rolled over", kT0, {}, {}}).outcome,
              CompleteOutcome::kSameResult);
}

// Issue 13 item 5: lost is the one final status a later word replaces (a unit's journal entry that
// turns up after all), with an event that keeps the first record; other final statuses stay refused.
TEST_F(StoreTest, ALostDoseTakesALaterResultAndKeepsItsReason) {
    auto store = open();
    const auto id = store->create_dose(dose_template()).id;
    DoseResult lost{
        DoseStatus::kLost, std::nullopt, "not_taken", kT0, {}, "no bridge took the command within its 60 s lifespan"};
    ASSERT_EQ(store->complete_dose(id, lost).outcome, CompleteOutcome::kApplied);
    EXPECT_EQ(store->get_dose(id)->reason, lost.reason);
    const Completion found = store->complete_dose(id, {DoseStatus::kDelivered, 20.1, "", kT0 + 5'000, kT0 + 1'000, {}});
    EXPECT_EQ(found.outcome, CompleteOutcome::kApplied);
    EXPECT_EQ(found.dose.status, DoseStatus::kDelivered);
    EXPECT_NEAR(*found.dose.delivered_g, 20.1, 1e-9);
    EXPECT_EQ(found.dose.reason, "");
    const auto events = store->list_events({}, 10).items;
    ASSERT_EQ(events.size(), 1u);
    EXPECT_EQ(events[0].kind, "dose_found_after_lost");
    EXPECT_NE(events[0].text.find("no bridge took the command"), std::string::npos) << events[0].text;
    // delivered is final: a later lost (or anything else) is a conflict, as before
    EXPECT_EQ(store->complete_dose(id, lost).outcome, CompleteOutcome::kConflict);
    EXPECT_EQ(store->get_dose(id)->status, DoseStatus::kDelivered);
}

TEST_F(StoreTest, DoseCallsRefuseBadInputWithClearErrors) {
    auto store = open();
    StoreError e = expect_store_error([&] { store->mark_sent(99, kT0); });
    EXPECT_EQ(e.code(), ErrorCode::kNotFound);
    EXPECT_NE(std::string(e.what()).find("no dose 99"), std::string::npos) << e.what();

    const auto id = store->create_dose(dose_template()).id;
    e = expect_store_error([&] { store->complete_dose(id, {DoseStatus::kRunning, 1.0, "", kT0, {}, {}}); });
    EXPECT_EQ(e.code(), ErrorCode::kInvalid);
    e = expect_store_error([&] { store->complete_dose(id, {DoseStatus::kDelivered, std::nullopt, "", kT0, {}, {}}); });
    EXPECT_EQ(e.code(), ErrorCode::kInvalid);

    NewDose bad = dose_template();
    bad.target_g = 0;
    e = expect_store_error([&] { store->create_dose(bad); });
    EXPECT_EQ(e.code(), ErrorCode::kInvalid);
    EXPECT_NE(std::string(e.what()).find("target_g"), std::string::npos) << e.what();
    bad = dose_template();
    bad.local_day = "15/01/2027";
    EXPECT_EQ(expect_store_error([&] { store->create_dose(bad); }).code(), ErrorCode::kInvalid);
    bad = dose_template();
    bad.meal_run = 42;
    e = expect_store_error([&] { store->create_dose(bad); });
    EXPECT_EQ(e.code(), ErrorCode::kNotFound);
    EXPECT_NE(std::string(e.what()).find("meal run 42"), std::string::npos) << e.what();
    // nothing of the refused writes is left
    EXPECT_EQ(store->list_doses({}, 100).items.size(), 1u);
}

TEST_F(StoreTest, DoseIdsAreNeverReusedAfterDeleteAndReopen) {
    {
        auto store = open();
        for (int i = 0; i < 3; ++i) store->create_dose(dose_template());
    }
    {
        // Someone removes the newest rows by hand (or a retention job does). A plain rowid
        // table would hand out 3 again; the dispenser would refuse it as a duplicate.
        sql::Db db = sql::Db::open(tmp.file());
        db.exec("DELETE FROM doses WHERE id >= 2");
    }
    {
        auto store = open();
        EXPECT_EQ(store->create_dose(dose_template()).id, 4u);
    }
    {
        sql::Db db = sql::Db::open(tmp.file());
        db.exec("DELETE FROM doses; VACUUM");
    }
    auto store = open();
    EXPECT_EQ(store->create_dose(dose_template()).id, 5u);
}

TEST_F(StoreTest, RequestIdMakesManualDosesIdempotent) {
    auto store = open();
    NewDose d = dose_template("D2", 300);
    d.requested_by = "ana";
    d.request_id = "abc";
    CreatedDose first = store->create_or_get_dose(d);
    EXPECT_TRUE(first.created);

    CreatedDose again = store->create_or_get_dose(d);  // the client retried after a timeout
    EXPECT_FALSE(again.created);
    EXPECT_EQ(again.dose.id, first.dose.id);

    StoreError e = expect_store_error([&] { store->create_dose(d); });
    EXPECT_EQ(e.code(), ErrorCode::kConflict);
    EXPECT_STREQ(e.what(), ("doses: request_id 'abc' already used by dose " + std::to_string(first.dose.id)).c_str());

    NewDose other = d;
    other.target_g = 500;
    e = expect_store_error([&] { store->create_or_get_dose(other); });
    EXPECT_EQ(e.code(), ErrorCode::kConflict);
    EXPECT_NE(std::string(e.what()).find("other parameters"), std::string::npos) << e.what();

    ASSERT_TRUE(store->find_by_request_id("abc"));
    EXPECT_EQ(store->find_by_request_id("abc")->id, first.dose.id);
    EXPECT_FALSE(store->find_by_request_id("nope"));
    // without a request_id nothing is unique
    EXPECT_NE(store->create_dose(dose_template()).id, store->create_dose(dose_template()).id);
    EXPECT_EQ(store->list_doses({}, 100).items.size(), 3u);
}

// Issue 17, risk: request_id was one namespace for all users, so one user's id returned another's dose. Rule: the
// key is unique per requested_by: the same key from another user is a new dose, from the same user the first one.
TEST_F(StoreTest, RequestIdIsScopedPerUser) {
    auto store = open();
    NewDose ana = dose_template("D2", 300);
    ana.requested_by = "ana";
    ana.request_id = "k-1";
    NewDose bob = ana;
    bob.requested_by = "bob";
    bob.target_g = 40;  // other parameters: no conflict, it is bob's own key
    const CreatedDose a1 = store->create_or_get_dose(ana);
    const CreatedDose b1 = store->create_or_get_dose(bob);
    ASSERT_TRUE(a1.created);
    ASSERT_TRUE(b1.created);
    EXPECT_NE(a1.dose.id, b1.dose.id);
    EXPECT_EQ(b1.dose.requested_by, "bob");
    EXPECT_DOUBLE_EQ(b1.dose.target_g, 40);
    const CreatedDose a2 = store->create_or_get_dose(ana);
    EXPECT_FALSE(a2.created);
    EXPECT_EQ(a2.dose.id, a1.dose.id);
    EXPECT_EQ(store->create_or_get_dose(bob).dose.id, b1.dose.id);
    ASSERT_TRUE(store->find_request("bob", "k-1"));
    EXPECT_EQ(store->find_request("bob", "k-1")->id, b1.dose.id);
    EXPECT_EQ(store->find_request("ana", "k-1")->id, a1.dose.id);
    EXPECT_FALSE(store->find_request("cy", "k-1"));
    // The database itself holds the rule: a second row with the same user and key is refused.
    EXPECT_EQ(expect_store_error([&] { store->create_dose(ana); }).code(), ErrorCode::kConflict);
}

// Migration 5 rebuilds the doses table: rows, ids and the id high-water mark (ids handed to units) survive, and
// two users' equal keys, impossible before, are possible after.
TEST_F(StoreTest, Migration5KeepsDosesAndTheIdHighWaterMark) {
    std::uint32_t kept = 0;
    {
        auto store = open();
        kept = store->create_dose(dose_template("D1", 100)).id;
        NewDose d = dose_template("D2", 200);
        d.requested_by = "ana";
        d.request_id = "r";
        store->create_dose(d);
        store->create_dose(dose_template("D3", 300));  // the newest, deleted below: its id must not come back
    }
    {
        sql::Db db = sql::Db::open(tmp.file());
        db.exec("PRAGMA user_version = 4");
        // Back to the v4 table: request_id UNIQUE on its own (as v1 made it), no reason (v6), the newest row gone.
        db.exec(
            "CREATE TABLE d4 AS SELECT id, pond, zone, dispenser, bus, unit_id, meal_run, target_g, delivered_g,"
            " error_g, controller, status, fault, requested_by, request_id, created_at, sent_at, started_at,"
            " finished_at, local_day FROM doses; DROP TABLE doses;"
            "CREATE TABLE doses (id INTEGER PRIMARY KEY AUTOINCREMENT, pond TEXT, zone TEXT, dispenser TEXT, bus TEXT,"
            " unit_id INTEGER, meal_run INTEGER, target_g REAL, delivered_g REAL, error_g REAL, controller TEXT,"
            " status TEXT, fault TEXT, requested_by TEXT, request_id TEXT UNIQUE, created_at INTEGER, sent_at INTEGER,"
            " started_at INTEGER, finished_at INTEGER, local_day TEXT);"
            "INSERT INTO doses SELECT * FROM d4 WHERE id < (SELECT max(id) FROM d4); DROP TABLE d4;"
            "UPDATE sqlite_sequence SET seq = 3 WHERE name = 'doses';"
            // and without the tables of v8
            "DROP TABLE trend_series; DROP TABLE trend_raw; DROP TABLE trend_minute; DROP TABLE trend_hour;"
            "DROP TABLE trend_marks;"
            // and of v10
            "DROP TABLE trend_raw_minute;"
            // and without those of v11
            "DROP TABLE webhook_endpoints; DROP TABLE webhook_queue; DROP TABLE webhook_deliveries;"
            // v12 (firmware images and roll-outs)
            "DROP TABLE firmware_images; DROP TABLE firmware_rollouts");
        EXPECT_THROW(db.exec("INSERT INTO doses (requested_by, request_id) VALUES ('bob', 'r')"), StoreError);
    }
    auto store = open();
    EXPECT_EQ(store->schema_version(), latest_schema_version());
    EXPECT_EQ(store->integrity_check(), "ok");
    ASSERT_TRUE(store->get_dose(kept));
    EXPECT_EQ(store->find_request("ana", "r")->dispenser, "D2");
    NewDose bob = dose_template("D2", 200);
    bob.requested_by = "bob";
    bob.request_id = "r";
    EXPECT_TRUE(store->create_or_get_dose(bob).created);
    EXPECT_EQ(store->find_request("bob", "r")->id, 4u) << "above the high-water mark 3, not max(id) + 1";
}

TEST_F(StoreTest, UnfinishedDosesAreWhatARestartMustReconcile) {
    auto store = open();
    std::vector<std::uint32_t> ids;
    for (int i = 0; i < 5; ++i) ids.push_back(store->create_dose(dose_template()).id);
    store->mark_sent(ids[1], kT0);
    store->mark_running(ids[2], kT0);
    store->complete_dose(ids[3], {DoseStatus::kDelivered, 250.0, "", kT0, {}, {}});
    store->complete_dose(ids[4], {DoseStatus::kFailed, 0.0, "motor", kT0, {}, {}});
    store.reset();
    store = open();
    auto open_doses = store->unfinished_doses();
    ASSERT_EQ(open_doses.size(), 3u);
    EXPECT_EQ(open_doses[0].id, ids[0]);
    EXPECT_EQ(open_doses[0].status, DoseStatus::kPending);
    EXPECT_EQ(open_doses[1].status, DoseStatus::kSent);
    EXPECT_EQ(open_doses[2].status, DoseStatus::kRunning);
}

TEST_F(StoreTest, PagingVisitsEveryRowOnceWhileRowsAreInserted) {
    auto store = open();
    std::set<std::uint32_t> before;
    for (int i = 0; i < 25; ++i) before.insert(store->create_dose(dose_template()).id);
    std::map<std::uint32_t, int> seen;
    std::string cursor;
    int pages = 0;
    for (;;) {
        auto page = store->list_doses({}, 4, cursor);
        ++pages;
        for (const auto& d : page.items) ++seen[d.id];
        // newest first within the page
        EXPECT_TRUE(std::is_sorted(page.items.rbegin(), page.items.rend(),
                                   [](const DoseRecord& a, const DoseRecord& b) { return a.id < b.id; }));
        store->create_dose(dose_template());  // the scheduler keeps writing meanwhile
        store->create_dose(dose_template());
        if (!page.next_cursor) break;
        cursor = *page.next_cursor;
    }
    EXPECT_EQ(pages, 7);  // 25 rows by 4
    for (auto id : before) EXPECT_EQ(seen[id], 1) << "dose " << id;
    for (auto [id, n] : seen) EXPECT_EQ(n, 1) << "dose " << id;
    EXPECT_EQ(seen.size(), before.size());
}

TEST_F(StoreTest, ListFiltersAndRejectsForeignCursors) {
    auto store = open();
    for (int i = 0; i < 6; ++i) {
        auto d = store->create_dose(dose_template(i % 2 ? "D2" : "D1", 100, kT0 + i * 1000));
        if (i < 2) store->complete_dose(d.id, {DoseStatus::kDelivered, 100.0, "", kT0 + i * 1000 + 1, {}, {}});
    }
    DoseFilter f;
    f.dispenser = "D2";
    EXPECT_EQ(store->list_doses(f, 10).items.size(), 3u);
    f = {};
    f.status = DoseStatus::kDelivered;
    EXPECT_EQ(store->list_doses(f, 10).items.size(), 2u);
    f = {};
    f.from_ms = kT0 + 2000;
    f.to_ms = kT0 + 4000;  // [from, to)
    auto r = store->list_doses(f, 10).items;
    ASSERT_EQ(r.size(), 2u);
    EXPECT_EQ(r[0].created_at_ms, kT0 + 3000);
    f = {};
    f.from_day = "2027-01-16";
    EXPECT_TRUE(store->list_doses(f, 10).items.empty());

    EXPECT_EQ(expect_store_error([&] { store->list_doses({}, 10, "garbage"); }).code(), ErrorCode::kInvalid);
    auto events_cursor = std::string("e.5");
    EXPECT_EQ(expect_store_error([&] { store->list_doses({}, 10, events_cursor); }).code(), ErrorCode::kInvalid);
    EXPECT_EQ(expect_store_error([&] { store->list_doses({}, 0); }).code(), ErrorCode::kInvalid);
}

TEST_F(StoreTest, ConcurrentWritersGetDistinctIds) {
    auto store = open();
    constexpr int kThreads = 4, kEach = 25;
    std::vector<std::vector<std::uint32_t>> got(kThreads);
    std::vector<std::thread> threads;
    for (int t = 0; t < kThreads; ++t) {
        threads.emplace_back([&, t] {
            for (int i = 0; i < kEach; ++i) {
                auto id = store->create_dose(dose_template("D" + std::to_string(t))).id;
                store->mark_sent(id, kT0);
                got[t].push_back(id);
            }
        });
    }
    for (auto& th : threads) th.join();
    std::set<std::uint32_t> all;
    for (auto& v : got) all.insert(v.begin(), v.end());
    EXPECT_EQ(all.size(), static_cast<std::size_t>(kThreads * kEach));
    EXPECT_EQ(*all.rbegin(), static_cast<std::uint32_t>(kThreads * kEach));
    EXPECT_EQ(store->integrity_check(), "ok");
}

}  // namespace
}  // namespace feeder::store::test

namespace feeder::store::test {
namespace {

TEST_F(StoreTest, DoseAndPageJsonHaveTheApiShape) {
    auto store = open();
    NewDose nd = dose_template();
    auto id = store->create_dose(nd).id;
    store->mark_running(id, kT0 + 1500);
    nlohmann::json j = *store->get_dose(id);
    for (const char* k : {"id", "pond", "zone", "dispenser", "meal", "target_g", "delivered_g", "error_g", "controller",
                          "status", "fault", "requested_by", "created_at", "started_at", "finished_at"}) {
        EXPECT_TRUE(j.contains(k)) << k;
    }
    EXPECT_EQ(j["status"], "running");
    EXPECT_EQ(j["started_at"], "2027-01-15T08:00:01.500Z");
    EXPECT_TRUE(j["meal"].is_null());
    EXPECT_TRUE(j["finished_at"].is_null());
    store->create_dose(nd);
    nlohmann::json p = page_json(store->list_doses({}, 1));
    EXPECT_EQ(p["items"].size(), 1u);
    EXPECT_EQ(p["items"][0]["id"], 2);
    EXPECT_TRUE(p["next_cursor"].is_string());
    EXPECT_TRUE(page_json(store->list_doses({}, 5))["next_cursor"].is_null());
}

}  // namespace
TEST_F(StoreTest, NewDatabaseStartsDoseIdsAtTheGivenBaseAndKeepsCounting) {
    StoreOptions o;
    o.first_dose_id = 61'000'000;
    {
        auto store = open(o);
        EXPECT_EQ(store->create_dose(dose_template()).id, 61'000'000u);
        EXPECT_EQ(store->create_dose(dose_template()).id, 61'000'001u);
    }
    // a later base (the gateway restarted later) does not move an existing sequence
    o.first_dose_id = 62'000'000;
    auto store = open(o);
    EXPECT_EQ(store->create_dose(dose_template()).id, 61'000'002u);
}

}  // namespace feeder::store::test
