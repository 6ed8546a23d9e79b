// Reports with hand-computed numbers: feed per day per pond/zone, FCR between samplings, CSV export quoting.
#include <nlohmann/json.hpp>

#include "feeder/store/format.hpp"
#include "feeder/store/json.hpp"
#include "feeder/time/time.hpp"
#include "store_test_util.hpp"

namespace feeder::store::test {
namespace {

constexpr TimeMs kDay = 86'400'000;

// A finished dose of `delivered_g` in pond/zone on local day `day`, finished at `finished`.
std::uint32_t fed(Store& s, const std::string& pond, const std::string& zone, const std::string& day, DoseStatus status,
                  std::optional<double> delivered_g, TimeMs finished = kT0) {
    NewDose d = dose_template("D-" + zone, delivered_g.value_or(100) > 0 ? delivered_g.value_or(100) : 100);
    d.pond = pond;
    d.zone = zone;
    d.local_day = day;
    auto id = s.create_dose(d).id;
    if (status != DoseStatus::kPending) s.complete_dose(id, {status, delivered_g, "", finished, {}, {}});
    return id;
}

class ReportTest : public StoreTest {
protected:
    void SetUp() override {
        store = open();
        Store& s = *store;
        fed(s, "P1", "P1-Z1", "2027-01-15", DoseStatus::kDelivered, 250);
        fed(s, "P1", "P1-Z1", "2027-01-15", DoseStatus::kDelivered, 240.5);
        fed(s, "P1", "P1-Z2", "2027-01-15", DoseStatus::kAborted, 100);           // partial feed still went in
        fed(s, "P1", "P1-Z2", "2027-01-15", DoseStatus::kPending, std::nullopt);  // not finished: not counted
        fed(s, "P1", "P1-Z2", "2027-01-15", DoseStatus::kLost, std::nullopt);     // nothing measured
        fed(s, "P2", "P2-Z1", "2027-01-15", DoseStatus::kDelivered, 500);
        fed(s, "P1", "P1-Z1", "2027-01-16", DoseStatus::kDelivered, 300);
        fed(s, "P1", "P1-Z2", "2027-01-16", DoseStatus::kFailed, 0.0);     // a dose, no feed
        fed(s, "P1", "P1-Z1", "2027-01-17", DoseStatus::kDelivered, 999);  // outside the range
    }
    std::unique_ptr<Store> store;
};

TEST_F(ReportTest, FeedPerDayPerPond) {
    auto rows = store->feed_report({"2027-01-15", "2027-01-16", FeedGroup::kPond, std::nullopt});
    ASSERT_EQ(rows.size(), 3u);
    EXPECT_EQ(rows[0].day, "2027-01-15");
    EXPECT_EQ(rows[0].pond, "P1");
    EXPECT_DOUBLE_EQ(rows[0].delivered_g, 590.5);  // 250 + 240.5 + 100
    EXPECT_EQ(rows[0].doses, 3);
    EXPECT_FALSE(rows[0].zone);
    EXPECT_EQ(rows[1].pond, "P2");
    EXPECT_DOUBLE_EQ(rows[1].delivered_g, 500);
    EXPECT_EQ(rows[1].doses, 1);
    EXPECT_EQ(rows[2].day, "2027-01-16");
    EXPECT_DOUBLE_EQ(rows[2].delivered_g, 300);  // 300 + 0
    EXPECT_EQ(rows[2].doses, 2);

    auto p2 = store->feed_report({"2027-01-15", "2027-01-17", FeedGroup::kPond, std::string("P2")});
    ASSERT_EQ(p2.size(), 1u);
    EXPECT_DOUBLE_EQ(p2[0].delivered_g, 500);
}

// Issue 14, finding 6: the pond's day total must count manual doses beside the meals' (381 g + 25.1 g manual).
TEST_F(ReportTest, TheDaysDeliveredCountsMealAndManualDosesAlike) {
    NewMealRun m;
    m.pond = "P1";
    m.meal = "m1";
    m.local_date = "2027-01-15";
    m.planned_g = 381;
    const auto run = store->claim_meal_run(m).id;
    NewDose meal_dose = dose_template("D-P1-Z1", 190.5);
    meal_dose.meal_run = run;
    const auto a = store->create_dose(meal_dose).id;
    store->complete_dose(a, {DoseStatus::kDelivered, 190.5, "", kT0, {}, {}});
    const auto b = store->create_dose(meal_dose).id;
    store->mark_running(b, kT0);
    store->update_progress(b, 90.0);  // running: what it delivered so far counts, as in the meal's own total
    const auto day = store->day_delivered("P1", "2027-01-15");
    // manual (the fixture's): 250 + 240.5 + 100 (aborted, partly in) + pending 0 + lost nothing
    EXPECT_DOUBLE_EQ(day.manual_g, 590.5);
    EXPECT_DOUBLE_EQ(day.meals_g, 280.5);
    EXPECT_DOUBLE_EQ(day.total_g, 871.0);
    EXPECT_EQ(day.doses, 7);
    EXPECT_EQ(day.manual_doses, 5);
    EXPECT_DOUBLE_EQ(store->day_delivered("P2", "2027-01-15").total_g, 500);
    EXPECT_DOUBLE_EQ(store->day_delivered("P1", "2027-01-18").total_g, 0);
    EXPECT_EQ(expect_store_error([&] { store->day_delivered("P1", "15/01/2027"); }).code(), ErrorCode::kInvalid);
}

TEST_F(ReportTest, FeedPerDayPerZone) {
    auto rows = store->feed_report({"2027-01-15", "2027-01-16", FeedGroup::kZone, std::nullopt});
    ASSERT_EQ(rows.size(), 5u);
    struct E {
        const char *day, *zone;
        double g;
        int n;
    };
    const E expect[] = {{"2027-01-15", "P1-Z1", 490.5, 2},
                        {"2027-01-15", "P1-Z2", 100, 1},
                        {"2027-01-15", "P2-Z1", 500, 1},
                        {"2027-01-16", "P1-Z1", 300, 1},
                        {"2027-01-16", "P1-Z2", 0, 1}};
    for (std::size_t i = 0; i < 5; ++i) {
        EXPECT_EQ(rows[i].day, expect[i].day) << i;
        EXPECT_EQ(rows[i].zone, std::string(expect[i].zone)) << i;
        EXPECT_DOUBLE_EQ(rows[i].delivered_g, expect[i].g) << i;
        EXPECT_EQ(rows[i].doses, expect[i].n) << i;
    }
    nlohmann::json j = rows[0];
    EXPECT_EQ(j["zone"], "P1-Z1");
}

TEST_F(ReportTest, FeedRangeIsChecked) {
    EXPECT_EQ(expect_store_error([&] {
                  store->feed_report({"2027-01-16", "2027-01-15", FeedGroup::kPond, {}});
              }).code(),
              ErrorCode::kInvalid);
    EXPECT_EQ(expect_store_error([&] {
                  store->feed_report({"2026-01-01", "2027-03-01", FeedGroup::kPond, {}});
              }).code(),
              ErrorCode::kInvalid);
    EXPECT_TRUE(store->feed_report({"2027-02-01", "2027-02-01", FeedGroup::kPond, {}}).empty());
}

TEST_F(StoreTest, FcrBetweenConsecutiveSamplings) {
    auto store = open();
    Store& s = *store;
    s.add_sampling({"P1", kT0, 100000, 2.0, "", "2027-01-15"});             // biomass 200 000 g
    s.add_sampling({"P1", kT0 + 7 * kDay, 95000, 3.0, "", "2027-01-22"});   // 285 000 g: +85 000
    s.add_sampling({"P1", kT0 + 14 * kDay, 80000, 3.5, "", "2027-01-29"});  // 280 000 g: -5 000 (mortality)
    s.add_sampling({"P2", kT0, 5000, 1.0, "", "2027-01-15"});               // one sampling only: no interval
    fed(s, "P1", "Z", "2027-01-14", DoseStatus::kDelivered, 777, kT0 - 1);  // before the first sampling
    fed(s, "P1", "Z", "2027-01-16", DoseStatus::kDelivered, 60000, kT0 + 1 * kDay);
    fed(s, "P1", "Z", "2027-01-21", DoseStatus::kDelivered, 42000, kT0 + 6 * kDay);
    fed(s, "P1", "Z", "2027-01-22", DoseStatus::kAborted, 10000, kT0 + 7 * kDay);  // [from, to): the second
    fed(s, "P1", "Z", "2027-01-25", DoseStatus::kDelivered, 20000, kT0 + 10 * kDay);
    fed(s, "P2", "Z", "2027-01-16", DoseStatus::kDelivered, 5555, kT0 + 1 * kDay);  // other pond

    auto rows = s.fcr_report(std::nullopt);
    ASSERT_EQ(rows.size(), 2u);
    EXPECT_EQ(rows[0].pond, "P1");
    EXPECT_EQ(rows[0].from_ms, kT0);
    EXPECT_EQ(rows[0].to_ms, kT0 + 7 * kDay);
    EXPECT_EQ(rows[0].from_day, "2027-01-15");
    EXPECT_EQ(rows[0].to_day, "2027-01-22");
    EXPECT_DOUBLE_EQ(rows[0].feed_g, 102000);
    EXPECT_DOUBLE_EQ(rows[0].biomass_gain_g, 85000);
    ASSERT_TRUE(rows[0].fcr);
    EXPECT_DOUBLE_EQ(*rows[0].fcr, 1.2);  // 102 000 / 85 000
    EXPECT_TRUE(rows[0].reason.empty());

    EXPECT_DOUBLE_EQ(rows[1].feed_g, 30000);
    EXPECT_DOUBLE_EQ(rows[1].biomass_gain_g, -5000);
    EXPECT_FALSE(rows[1].fcr);
    EXPECT_NE(rows[1].reason.find("did not increase"), std::string::npos) << rows[1].reason;
    nlohmann::json j = rows[1];
    EXPECT_TRUE(j["fcr"].is_null());
    EXPECT_EQ(j["from"], "2027-01-22");

    EXPECT_TRUE(s.fcr_report(std::string("P2")).empty());
    EXPECT_EQ(s.fcr_report(std::string("P1")).size(), 2u);
}

// Minimal RFC 4180 reader for checking the export (quoted fields, doubled quotes, CRLF records).
std::vector<std::vector<std::string>> parse_csv(const std::string& text) {
    std::vector<std::vector<std::string>> rows(1, std::vector<std::string>(1));
    bool quoted = false;
    for (std::size_t i = 0; i < text.size(); ++i) {
        char c = text[i];
        if (quoted) {
            if (c == '"' && i + 1 < text.size() && text[i + 1] == '"') {
                rows.back().back() += '"';
                ++i;
            } else if (c == '"') {
                quoted = false;
            } else {
                rows.back().back() += c;
            }
        } else if (c == '"') {
            quoted = true;
        } else if (c == ',') {
            rows.back().emplace_back();
        } else if (c == '\r' && i + 1 < text.size() && text[i + 1] == '\n') {
            ++i;
            rows.emplace_back(1);
        } else {
            rows.back().back() += c;
        }
    }
    if (rows.back().size() == 1 && rows.back()[0].empty()) rows.pop_back();
    return rows;
}

TEST_F(StoreTest, CsvExportQuotesCommasAndQuotes) {
    auto store = open();
    NewDose d = dose_template("D1", 250);
    d.requested_by = "Smith, \"J\"";
    d.request_id = "r-1";
    auto id = store->create_dose(d).id;
    store->mark_running(id, kT0 + 1000);
    store->complete_dose(id, {DoseStatus::kAborted, 12.5, "jam\nline 2", kT0 + 2000, {}, {}});
    store->create_dose(dose_template("D2", 100));

    const std::string csv = store->export_doses_csv({});
    const std::string header =
        "id,created_at,local_day,pond,zone,dispenser,bus,unit_id,meal_run,target_g,delivered_g,error_g,"
        "controller,status,fault,requested_by,request_id,sent_at,started_at,finished_at,reason,created_local,"
        "started_local,finished_local\r\n";
    ASSERT_EQ(csv.substr(0, header.size()), header);
    EXPECT_NE(csv.find(",\"Smith, \"\"J\"\"\","), std::string::npos) << csv;
    EXPECT_NE(csv.find(",\"jam\nline 2\","), std::string::npos) << csv;
    EXPECT_EQ(csv.substr(csv.size() - 2), "\r\n");

    auto rows = parse_csv(csv);
    ASSERT_EQ(rows.size(), 3u);
    for (const auto& r : rows) EXPECT_EQ(r.size(), 24u);
    const auto& r1 = rows[1];  // oldest first
    EXPECT_EQ(r1[0], std::to_string(id));
    EXPECT_EQ(r1[1], "2027-01-15T08:00:00.000Z");
    EXPECT_EQ(r1[9], "250");
    EXPECT_EQ(r1[10], "12.5");
    EXPECT_EQ(r1[11], "-237.5");
    EXPECT_EQ(r1[13], "aborted");
    EXPECT_EQ(r1[14], "jam\nline 2");
    EXPECT_EQ(r1[15], "Smith, \"J\"");
    EXPECT_EQ(r1[16], "r-1");
    EXPECT_EQ(r1[17], "2027-01-15T08:00:01.000Z");  // a running dose was sent
    EXPECT_EQ(r1[19], "2027-01-15T08:00:02.000Z");
    EXPECT_EQ(rows[2][10], "");  // null delivered_g: empty field
    EXPECT_EQ(rows[2][8], "");

    DoseFilter f;
    f.dispenser = "D2";
    EXPECT_EQ(parse_csv(store->export_doses_csv(f)).size(), 2u);
}

// Issue 14, finding 7: the CSV had float noise (0.12000000000000455) and UTC times only. Rule: grams to the
// milligram (never "-0"), and the times also in the farm's zone with its offset.
TEST_F(StoreTest, CsvExportHasNoFloatNoiseAndFarmLocalTimes) {
    auto store = open();
    NewDose d = dose_template("D1", 25.1);
    auto id = store->create_dose(d).id;
    store->mark_running(id, kT0 + 1000);
    store->complete_dose(id, {DoseStatus::kDelivered, 25.1 + 0.12000000000000455, "", kT0 + 2000, {}, {}});
    auto id2 = store->create_dose(dose_template("D1", 10)).id;
    store->mark_running(id2, kT0 + 3000);
    store->complete_dose(id2, {DoseStatus::kDelivered, 10.0 - 1e-9, "", kT0 + 4000, {}, {}});
    const auto rows = parse_csv(store->export_doses_csv({}, time::Zone("Asia/Ho_Chi_Minh")));
    ASSERT_EQ(rows.size(), 3u);
    const auto& r = rows[1];
    EXPECT_EQ(r[9], "25.1");
    EXPECT_EQ(r[10], "25.22");
    EXPECT_EQ(r[11], "0.12") << "the error to the milligram";
    EXPECT_EQ(rows[2][11], "0") << "not -0";
    EXPECT_EQ(r[1], "2027-01-15T08:00:00.000Z");
    EXPECT_EQ(r[21], "2027-01-15T15:00:00+07:00") << "created, farm-local";
    EXPECT_EQ(r[22], "2027-01-15T15:00:01+07:00");
    EXPECT_EQ(r[23], "2027-01-15T15:00:02+07:00");
    EXPECT_EQ(parse_csv(store->export_doses_csv({}))[1][21], "2027-01-15T08:00:00+00:00") << "UTC without a zone";
}

// Issue 17, defect 2: text a spreadsheet would evaluate is defused (OWASP: a leading ' and the field
// quoted); the numbers the server writes, negative ones included, stay numbers.
TEST_F(StoreTest, CsvExportDefusesFormulasInTextFields) {
    auto store = open();
    const std::string attacks[] = {
        "=HYPERLINK(\"http://x\"&A1,\"x\")", "+1+1", "-2+3", "@SUM(A1:A2)", "\t=1+1", "\r=1+1"};
    for (const std::string& a : attacks) {
        NewDose d = dose_template("D1", 250);
        d.request_id = a;
        d.requested_by = a;
        auto id = store->create_dose(d).id;
        store->mark_running(id, kT0 + 1000);
        store->complete_dose(id, {DoseStatus::kAborted, 12.5, a, kT0 + 2000, {}, {}});
    }
    const std::string csv = store->export_doses_csv({});
    const auto rows = parse_csv(csv);
    ASSERT_EQ(rows.size(), 1u + std::size(attacks));
    for (std::size_t i = 0; i < std::size(attacks); ++i) {
        SCOPED_TRACE(attacks[i]);
        const auto& r = rows[i + 1];
        ASSERT_EQ(r.size(), 24u);
        for (std::size_t col : {14u, 15u, 16u}) EXPECT_EQ(r[col], "'" + attacks[i]) << "column " << col;
        EXPECT_EQ(r[11], "-237.5") << "a number the server wrote stays a number";
    }
    // The defused field is quoted in the file, so the quote is the first thing a spreadsheet sees.
    EXPECT_NE(csv.find(",\"'+1+1\","), std::string::npos) << csv;
    EXPECT_NE(csv.find(",\"'=HYPERLINK(\"\"http://x\"\"&A1,\"\"x\"\")\","), std::string::npos) << csv;
    EXPECT_EQ(csv.find(",=HYPERLINK"), std::string::npos) << csv;
    EXPECT_EQ(csv.find(",+1+1"), std::string::npos) << csv;
}

TEST_F(StoreTest, CsvExportPagesThroughManyRows) {
    StoreOptions fast;  // 1203 commits: skip the fsync of each, durability is not under test here
    fast.synchronous = StoreOptions::Sync::kNormal;
    auto store = open(fast);
    for (int i = 0; i < 1203; ++i) store->create_dose(dose_template());
    int chunks = 0;
    std::string all;
    store->export_doses_csv({}, [&](std::string_view s) {
        ++chunks;
        all.append(s);
    });
    auto rows = parse_csv(all);
    ASSERT_EQ(rows.size(), 1204u);
    for (std::size_t i = 1; i < rows.size(); ++i) ASSERT_EQ(rows[i][0], std::to_string(i));
    EXPECT_EQ(chunks, 4);  // header, then pages of 500, 500, 203
}

TEST(Format, TimesNumbersAndFields) {
    EXPECT_EQ(time::format_utc_ms(0), "1970-01-01T00:00:00.000Z");
    EXPECT_EQ(time::format_utc_ms(-1), "1969-12-31T23:59:59.999Z");
    EXPECT_EQ(time::format_utc_ms(kT0 + 123), "2027-01-15T08:00:00.123Z");
    EXPECT_EQ(format_number(0.1), "0.1");
    EXPECT_EQ(format_number(250), "250");
    EXPECT_EQ(csv_field("plain"), "plain");
    EXPECT_EQ(csv_field("a,b"), "\"a,b\"");
    EXPECT_EQ(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
    EXPECT_EQ(csv_field(""), "");
    EXPECT_EQ(csv_text_field("plain"), "plain");
    EXPECT_EQ(csv_text_field("a,b"), "\"a,b\"");
    EXPECT_EQ(csv_text_field(""), "");
    for (const char* formula : {"=1+1", "+1", "-1", "@A1", "\t=1", "\r=1"})
        EXPECT_EQ(csv_text_field(formula), "\"'" + std::string(formula) + "\"") << formula;
    EXPECT_EQ(csv_text_field("a=1"), "a=1");  // only the first character makes a formula
}

}  // namespace
}  // namespace feeder::store::test
