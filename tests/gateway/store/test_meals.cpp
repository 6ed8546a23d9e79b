// Meal runs: claimed exactly once (across reopen and threads), status rules, linked doses and their sum.
#include <atomic>
#include <thread>

#include "feeder/store/json.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

NewMealRun meal(const std::string& pond = "P1", const std::string& m = "m1", const std::string& day = "2027-01-15") {
    NewMealRun r;
    r.pond = pond;
    r.meal = m;
    r.local_date = day;
    r.local_time = "06:30";
    r.scheduled_at_ms = kT0;
    r.planned_g = 1200;
    r.plan_json = R"({"zones":[{"zone":"P1-Z1","mass_g":1200}]})";
    r.now_ms = kT0 - 60'000;
    return r;
}

TEST_F(StoreTest, MealRunIsClaimedOnceAcrossReopen) {
    std::int64_t id;
    {
        auto store = open();
        MealClaim c = store->claim_meal_run(meal());
        EXPECT_TRUE(c.inserted);
        EXPECT_EQ(c.status, MealStatus::kPending);
        id = c.id;
        EXPECT_TRUE(store->set_meal_status(id, MealStatus::kRunning, "", kT0));
        MealClaim again = store->claim_meal_run(meal());
        EXPECT_FALSE(again.inserted);
        EXPECT_EQ(again.id, id);
    }
    auto store = open();  // the gateway restarted mid-meal
    MealClaim c = store->claim_meal_run(meal());
    EXPECT_FALSE(c.inserted);
    EXPECT_EQ(c.id, id);
    EXPECT_EQ(c.status, MealStatus::kRunning);
    // another meal, pond or day is another run
    EXPECT_TRUE(store->claim_meal_run(meal("P1", "m2")).inserted);
    EXPECT_TRUE(store->claim_meal_run(meal("P2", "m1")).inserted);
    EXPECT_TRUE(store->claim_meal_run(meal("P1", "m1", "2027-01-16")).inserted);
}

// Issue 14: short and stopped are final, and an ended meal says how many grams it did not deliver.
TEST_F(StoreTest, ShortAndStoppedAreFinalWithTheGramsShort) {
    auto store = open();
    const auto id = store->claim_meal_run(meal()).id;
    EXPECT_FALSE(store->get_meal_run(id)->short_g) << "pending: nothing to say yet";
    store->set_meal_status(id, MealStatus::kRunning, "", kT0);
    EXPECT_FALSE(store->get_meal_run(id)->short_g);
    NewDose d = dose_template("D1", 100);
    d.meal_run = id;
    const auto dose_id = store->create_dose(d).id;
    store->complete_dose(dose_id, {DoseStatus::kAborted, 40.0, "stopped", kT0 + 10, {}, {}});
    EXPECT_TRUE(store->set_meal_status(id, MealStatus::kStopped, "stopped (stop-all)", kT0 + 20));
    const auto m = store->get_meal_run(id);
    ASSERT_TRUE(m->short_g);
    EXPECT_DOUBLE_EQ(*m->short_g, m->planned_g - 40.0);
    EXPECT_TRUE(m->finished_at_ms);
    EXPECT_EQ(nlohmann::json(*m)["status"], "stopped");
    EXPECT_EQ(expect_store_error([&] { store->set_meal_status(id, MealStatus::kRunning, "", kT0 + 30); }).code(),
              ErrorCode::kConflict);
    const auto other = store->claim_meal_run(meal("P1", "m2")).id;
    store->set_meal_status(other, MealStatus::kRunning, "", kT0);
    EXPECT_TRUE(store->set_meal_status(other, MealStatus::kShort, "short", kT0 + 20));
    EXPECT_TRUE(is_final(MealStatus::kShort));
    EXPECT_EQ(meal_status_from_string("short"), MealStatus::kShort);
    EXPECT_EQ(meal_status_from_string("stopped"), MealStatus::kStopped);
}

TEST_F(StoreTest, ConcurrentClaimsInsertOnce) {
    auto store = open();
    std::atomic<int> inserted{0};
    std::vector<std::thread> threads;
    for (int t = 0; t < 4; ++t) {
        threads.emplace_back([&] {
            for (int i = 0; i < 10; ++i) {
                if (store->claim_meal_run(meal()).inserted) ++inserted;
            }
        });
    }
    for (auto& th : threads) th.join();
    EXPECT_EQ(inserted.load(), 1);
}

TEST_F(StoreTest, MealStatusRulesAndTimes) {
    auto store = open();
    const auto id = store->claim_meal_run(meal()).id;
    EXPECT_TRUE(store->set_meal_status(id, MealStatus::kHeld, "DO 2.1 mg/L below 3.0", kT0));
    EXPECT_FALSE(store->set_meal_status(id, MealStatus::kHeld, "DO 2.4 mg/L below 3.0", kT0 + 1));
    EXPECT_EQ(store->get_meal_run(id)->reason, "DO 2.4 mg/L below 3.0");
    EXPECT_TRUE(store->set_meal_status(id, MealStatus::kRunning, "", kT0 + 100));
    EXPECT_TRUE(store->set_meal_status(id, MealStatus::kDone, "", kT0 + 900));
    auto m = store->get_meal_run(id);
    EXPECT_EQ(m->status, MealStatus::kDone);
    EXPECT_EQ(m->started_at_ms, kT0 + 100);
    EXPECT_EQ(m->finished_at_ms, kT0 + 900);
    EXPECT_EQ(m->plan_json, meal().plan_json);
    EXPECT_EQ(m->local_time, "06:30");

    StoreError e = expect_store_error([&] { store->set_meal_status(id, MealStatus::kRunning, "", kT0 + 1000); });
    EXPECT_EQ(e.code(), ErrorCode::kConflict);
    EXPECT_NE(std::string(e.what()).find("done"), std::string::npos) << e.what();
    EXPECT_EQ(expect_store_error([&] { store->set_meal_status(999, MealStatus::kDone, "", kT0); }).code(),
              ErrorCode::kNotFound);
    NewMealRun bad = meal("P9");
    bad.plan_json = "{not json";
    EXPECT_EQ(expect_store_error([&] { store->claim_meal_run(bad); }).code(), ErrorCode::kInvalid);
    EXPECT_FALSE(store->find_meal_run("P9", "m1", "2027-01-15"));
}

TEST_F(StoreTest, MealRunLinksItsDosesAndSumsDelivered) {
    auto store = open();
    const auto id = store->claim_meal_run(meal()).id;
    std::vector<std::uint32_t> ids;
    for (double g : {400.0, 400.0, 400.0}) {
        NewDose d = dose_template("D1", g);
        d.meal_run = id;
        ids.push_back(store->create_dose(d).id);
    }
    store->create_dose(dose_template());  // a manual dose, not in the meal
    store->complete_dose(ids[0], {DoseStatus::kDelivered, 398.5, "", kT0, {}, {}});
    store->complete_dose(ids[1], {DoseStatus::kAborted, 120.25, "stop-all", kT0, {}, {}});
    auto m = store->find_meal_run("P1", "m1", "2027-01-15");
    ASSERT_TRUE(m);
    EXPECT_EQ(m->dose_ids, ids);
    EXPECT_DOUBLE_EQ(m->delivered_g, 398.5 + 120.25);
    DoseFilter f;
    f.meal_run = id;
    EXPECT_EQ(store->list_doses(f, 10).items.size(), 3u);
}

TEST_F(StoreTest, MealRunsListByDateAndPondPaged) {
    auto store = open();
    for (const char* pond : {"P1", "P2"}) {
        for (const char* m : {"m1", "m2", "m3"}) {
            store->claim_meal_run(meal(pond, m, "2027-01-15"));
            store->claim_meal_run(meal(pond, m, "2027-01-16"));
        }
    }
    MealFilter f;
    f.local_date = "2027-01-15";
    f.pond = "P2";
    auto p1 = store->list_meal_runs(f, 2);
    ASSERT_EQ(p1.items.size(), 2u);
    ASSERT_TRUE(p1.next_cursor);
    auto p2 = store->list_meal_runs(f, 2, *p1.next_cursor);
    ASSERT_EQ(p2.items.size(), 1u);
    EXPECT_FALSE(p2.next_cursor);
    for (const auto* p : {&p1, &p2}) {
        for (const auto& m : p->items) {
            EXPECT_EQ(m.pond, "P2");
            EXPECT_EQ(m.local_date, "2027-01-15");
        }
    }
    EXPECT_EQ(p2.items[0].meal, "m1");  // newest first: m3, m2, then m1
}

}  // namespace
}  // namespace feeder::store::test
