// Store opening and schema migrations: from empty, from v1, a newer file refused, a failed migration undone.
#include <sqlite3.h>

#include <fstream>

#include "feeder/store/migrations.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

std::string table_list(sql::Db& db) {
    sql::Stmt st(db,
                 "SELECT group_concat(name, ',') FROM (SELECT name FROM sqlite_master "
                 "WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY name)");
    return st.step() ? st.col_text(0) : "";
}

TEST_F(StoreTest, OpensEmptyFileAtLatestVersionInWalMode) {
    {
        auto store = open();
        EXPECT_EQ(store->schema_version(), latest_schema_version());
        EXPECT_EQ(store->integrity_check(), "ok");
    }
    sql::Db db = sql::Db::open(tmp.file());
    EXPECT_EQ(db.query_int("PRAGMA user_version"), latest_schema_version());
    EXPECT_EQ(db.query_int("PRAGMA application_id"), kApplicationId);
    EXPECT_EQ(db.query_text("PRAGMA journal_mode"), "wal");  // persistent in the file
    EXPECT_EQ(table_list(db),
              "audit,doses,events,firmware_images,firmware_rollouts,kv,meal_runs,observations,samplings,state_samples,"
              "trend_hour,trend_marks,trend_minute,"
              "trend_raw,trend_raw_minute,trend_series,users,webhook_deliveries,webhook_endpoints,webhook_queue");
}

TEST_F(StoreTest, ReopenKeepsDataAndVersion) {
    std::uint32_t id;
    {
        auto store = open();
        id = store->create_dose(dose_template()).id;
    }
    auto store = open();
    EXPECT_EQ(store->schema_version(), latest_schema_version());
    ASSERT_TRUE(store->get_dose(id));
    EXPECT_EQ(store->get_dose(id)->dispenser, "D1");
}

TEST_F(StoreTest, MigratesVersion1DatabaseToLatest) {
    {
        // A database as the first release left it: only migration 1, with a dose in it.
        sql::Db db = sql::Db::open(tmp.file());
        ASSERT_EQ(migrate(db, 1), 1);
        db.exec(
            "INSERT INTO meal_runs (pond, meal, local_date, scheduled_at, planned_g, created_at, updated_at) "
            "VALUES ('P1', 'm1', '2027-01-15', 1, 500, 1, 1)");
        db.exec(
            "INSERT INTO doses (pond, zone, dispenser, bus, unit_id, meal_run, target_g, controller, "
            "requested_by, created_at, local_day) VALUES ('P1','Z1','D7','b',3,1,120.5,'p','scheduler',5,"
            "'2027-01-15')");
        EXPECT_EQ(table_list(db), "audit,doses,events,kv,meal_runs,users");
    }
    auto store = open();
    EXPECT_EQ(store->schema_version(), latest_schema_version());
    auto d = store->get_dose(1);
    ASSERT_TRUE(d);
    EXPECT_EQ(d->dispenser, "D7");
    EXPECT_DOUBLE_EQ(d->target_g, 120.5);
    EXPECT_EQ(d->meal_run, 1);
    // the tables of v2 and v3 work
    EXPECT_EQ(store->add_sampling({"P1", kT0, 1000, 2.5, "ana", "2027-01-15"}).id, 1);
    EXPECT_TRUE(store->maybe_record_state("D7", kT0, 900.0, 0.0, true));
    // ids continue after the migrated row
    EXPECT_EQ(store->create_dose(dose_template()).id, 2u);
}

TEST_F(StoreTest, RefusesDatabaseFromNewerBuild) {
    {
        sql::Db db = sql::Db::open(tmp.file());
        migrate(db);
        db.exec("PRAGMA user_version = " + std::to_string(latest_schema_version() + 1));
    }
    StoreError e = expect_store_error([&] { open(); });
    EXPECT_EQ(e.code(), ErrorCode::kSchema);
    EXPECT_NE(std::string(e.what()).find("newer than this build knows"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(tmp.file()), std::string::npos) << e.what();
}

TEST_F(StoreTest, RefusesForeignSqliteFileAndNonDatabase) {
    {
        sql::Db db = sql::Db::open(tmp.file());
        db.exec("PRAGMA application_id = 1234; CREATE TABLE t (x)");
    }
    StoreError e = expect_store_error([&] { open(); });
    EXPECT_EQ(e.code(), ErrorCode::kSchema);
    EXPECT_NE(std::string(e.what()).find("not a feeder store"), std::string::npos) << e.what();

    const std::string junk = tmp.file("junk.sqlite");
    std::ofstream(junk) << std::string(4096, 'x');
    StoreError e2 = expect_store_error([&] { Store::open(junk); });
    EXPECT_EQ(e2.code(), ErrorCode::kCorrupt) << e2.what();
}

TEST_F(StoreTest, FailedMigrationLeavesPreviousVersionIntact) {
    {
        sql::Db db = sql::Db::open(tmp.file());
        migrate(db, 1);
        // something in the way of migration 2 (which creates observations, then samplings)
        db.exec("CREATE TABLE samplings (x)");
    }
    StoreError e = expect_store_error([&] { open(); });
    EXPECT_NE(std::string(e.what()).find("migration 2"), std::string::npos) << e.what();
    sql::Db db = sql::Db::open(tmp.file());
    EXPECT_EQ(db.query_int("PRAGMA user_version"), 1);
    // migration 2 created observations before failing: rolled back with it
    EXPECT_EQ(db.query_int("SELECT count(*) FROM sqlite_master WHERE name = 'observations'"), 0);
}

// Migration 7 rebuilds meal_runs (a CHECK cannot be altered) while doses refer to it: the rows, their links, the
// id sequence and the foreign keys survive, and the new outcomes are accepted.
TEST_F(StoreTest, Migration7KeepsMealRunsAndTheirDosesAndAcceptsShortAndStopped) {
    {
        sql::Db db = sql::Db::open(tmp.file());
        db.exec("PRAGMA foreign_keys = ON");  // as Store::open runs the migrations
        ASSERT_EQ(migrate(db, 6), 6);
        db.exec(
            "INSERT INTO meal_runs (pond, meal, local_date, local_time, scheduled_at, planned_g, status, reason, "
            "created_at, updated_at, finished_at) VALUES ('P1', 'm1', '2027-01-15', '06:00', 1, 162.1, 'done', "
            "'3 doses, 0.0 g of 162.1 g planned, 3 not delivered', 1, 2, 2)");
        db.exec(
            "INSERT INTO doses (pond, zone, dispenser, bus, unit_id, meal_run, target_g, controller, "
            "requested_by, created_at, local_day) VALUES ('P1','Z1','D7','b',3,1,54.0,'p','scheduler',5,"
            "'2027-01-15')");
        db.exec("DELETE FROM meal_runs WHERE id > 1");  // nothing: the sequence stays at 1 anyway
        EXPECT_THROW(db.exec("UPDATE meal_runs SET status = 'short' WHERE id = 1"), StoreError) << "v6 refuses it";
        ASSERT_EQ(migrate(db, 7), 7);
        EXPECT_EQ(db.query_int("PRAGMA foreign_keys"), 1) << "put back after the rebuild";
        db.exec("UPDATE meal_runs SET status = 'stopped' WHERE id = 1");
        EXPECT_THROW(db.exec("UPDATE meal_runs SET status = 'bogus' WHERE id = 1"), StoreError);
        EXPECT_THROW(db.exec("UPDATE doses SET meal_run = 99 WHERE id = 1"), StoreError) << "doses still refer to it";
    }
    auto store = open();
    const auto m = store->get_meal_run(1);
    ASSERT_TRUE(m);
    EXPECT_EQ(m->status, MealStatus::kStopped);
    EXPECT_DOUBLE_EQ(m->planned_g, 162.1);
    EXPECT_EQ(m->local_time, "06:00");
    EXPECT_EQ(m->dose_ids, std::vector<std::uint32_t>{1});
    ASSERT_TRUE(m->short_g);
    EXPECT_DOUBLE_EQ(*m->short_g, 162.1);
    NewMealRun next;
    next.pond = "P1";
    next.meal = "m2";
    next.local_date = "2027-01-15";
    next.planned_g = 10;
    EXPECT_EQ(store->claim_meal_run(next).id, 2) << "ids continue";
    EXPECT_EQ(store->integrity_check(), "ok");
}

TEST(Migrations, VersionsAreConsecutiveFromOne) {
    int expect = 1;
    for (const Migration& m : migrations()) {
        EXPECT_EQ(m.version, expect++);
    }
    EXPECT_EQ(latest_schema_version(), expect - 1);
}

}  // namespace
}  // namespace feeder::store::test
