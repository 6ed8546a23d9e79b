// Reports: feed per day per pond/zone, FCR between samplings, and the RFC 4180 CSV export of doses.
#include "feeder/store/format.hpp"
#include "feeder/time/time.hpp"
#include "internal.hpp"

namespace feeder::store {

using namespace detail;

namespace {

// "+07:00", "-05:00" (minutes east of UTC)
std::string utc_offset_text(int off_min) {
    const int a = (off_min < 0 ? -off_min : off_min) % (24 * 60);
    const auto digit = [](int v) { return static_cast<char>('0' + v); };
    return {off_min < 0 ? '-' : '+', digit(a / 600), digit(a / 60 % 10), ':', digit(a % 60 / 10), digit(a % 10)};
}

// Feed that went into the water: final doses with a measured mass (an aborted or failed dose
// still dropped what it delivered). Running doses are not counted until they end.
// "+status": no index on status may lead these queries to every final dose of the history; the reports' own
// indexes (day and pond, pond and end time) narrow far better.
const char* const kFedDoses = "+status IN ('delivered', 'aborted', 'failed') AND delivered_g IS NOT NULL";

constexpr int kMaxReportDays = 366;

// Day number of a "YYYY-MM-DD" that check_day has passed (digits in place; an out-of-range day counts on
// into the next month, as date's year_month_day does).
std::int64_t day_number(const std::string& day) {
    return time::days_from_civil(
        time::Date{std::stoi(day.substr(0, 4)), std::stoi(day.substr(5, 2)), std::stoi(day.substr(8, 2))});
}

}  // namespace

const char* const kDoseCsvColumns[] = {
    "id",           "created_at",    "local_day",     "pond",           "zone",
    "dispenser",    "bus",           "unit_id",       "meal_run",       "target_g",
    "delivered_g",  "error_g",       "controller",    "status",         "fault",
    "requested_by", "request_id",    "sent_at",       "started_at",     "finished_at",
    "reason",       "created_local", "started_local", "finished_local", nullptr};

std::vector<FeedRow> Store::feed_report(const FeedQuery& q) const {
    check_day(q.from_day, "reports", "from_day");
    check_day(q.to_day, "reports", "to_day");
    const std::int64_t days = day_number(q.to_day) - day_number(q.from_day) + 1;
    if (days < 1) invalid("reports: to_day " + q.to_day + " is before from_day " + q.from_day);
    if (days > kMaxReportDays) {
        invalid("reports: " + std::to_string(days) + " days asked, at most " + std::to_string(kMaxReportDays));
    }
    const bool by_zone = q.group == FeedGroup::kZone;
    Where w;
    w.add("local_day >= ?", Where::Value(q.from_day));
    w.add("local_day <= ?", Where::Value(q.to_day));
    w.add_raw(kFedDoses);
    w.add("pond = ?", q.pond);
    const std::string keys = by_zone ? "local_day, pond, zone" : "local_day, pond";
    return read("reports: feed", [&](sql::Db& db) {
        sql::Stmt st(db, "SELECT local_day, pond, " + std::string(by_zone ? "zone" : "NULL") +
                             ", total(delivered_g), count(*) FROM doses" + w.sql() + " GROUP BY " + keys +
                             " ORDER BY " + keys);
        w.bind(st);
        std::vector<FeedRow> rows;
        while (st.step()) {
            rows.push_back({st.col_text(0), st.col_text(1), st.col_opt_text(2), st.col_double(3), st.col_int(4)});
        }
        return rows;
    });
}

DayDelivered Store::day_delivered(const std::string& pond, const std::string& local_day) const {
    check_nonempty(pond, "reports", "pond");
    check_day(local_day, "reports", "local_day");
    return read("reports: day delivered", [&](sql::Db& db) {
        // every dose of the day: a manual one lands in the pond as a meal's does
        sql::Stmt st(db,
                     "SELECT total(delivered_g), total(CASE WHEN meal_run IS NULL THEN delivered_g END), "
                     "total(CASE WHEN meal_run IS NOT NULL THEN delivered_g END), count(*), "
                     "count(CASE WHEN meal_run IS NULL THEN 1 END) FROM doses WHERE pond = ? AND local_day = ?");
        st.bind_all(pond, local_day);
        DayDelivered d;
        if (st.step()) {
            d.total_g = st.col_double(0);
            d.manual_g = st.col_double(1);
            d.meals_g = st.col_double(2);
            d.doses = st.col_int(3);
            d.manual_doses = st.col_int(4);
        }
        return d;
    });
}

std::vector<FcrRow> Store::fcr_report(const std::optional<std::string>& pond) const {
    Where w;
    w.add("pond = ?", pond);
    return read("reports: fcr", [&](sql::Db& db) {
        // One read transaction: the samplings and the feed sums come from the same snapshot.
        sql::Txn txn(db, sql::Txn::Kind::kDeferred);
        sql::Stmt st(db,
                     "SELECT pond, at, count, abw_g, local_day FROM samplings" + w.sql() + " ORDER BY pond, at, id");
        w.bind(st);
        struct S {
            std::string pond;
            TimeMs at;
            double biomass_g;
            std::string day;
        };
        std::vector<S> samplings;
        while (st.step()) {
            samplings.push_back(
                {st.col_text(0), st.col_int(1), static_cast<double>(st.col_int(2)) * st.col_double(3), st.col_text(4)});
        }
        sql::Stmt feed(db, std::string("SELECT total(delivered_g) FROM doses WHERE pond = ? AND finished_at >= ? "
                                       "AND finished_at < ? AND ") +
                               kFedDoses);
        std::vector<FcrRow> rows;
        for (std::size_t i = 1; i < samplings.size(); ++i) {
            const S& a = samplings[i - 1];
            const S& b = samplings[i];
            if (a.pond != b.pond) continue;
            FcrRow r;
            r.pond = b.pond;
            r.from_ms = a.at;
            r.to_ms = b.at;
            r.from_day = a.day;
            r.to_day = b.day;
            feed.reset();
            feed.bind_all(b.pond, a.at, b.at);
            r.feed_g = feed.step() ? feed.col_double(0) : 0.0;
            r.biomass_gain_g = b.biomass_g - a.biomass_g;
            if (r.biomass_gain_g > 0) {
                r.fcr = r.feed_g / r.biomass_gain_g;
            } else {
                // a loss or no change (mortality, a sampling error): a ratio would be meaningless
                r.reason = "biomass did not increase (gain " + format_number(r.biomass_gain_g) + " g)";
            }
            rows.push_back(std::move(r));
        }
        txn.commit();
        return rows;
    });
}

void Store::export_doses_csv(const DoseFilter& f, const std::function<void(std::string_view)>& sink,
                             const time::Zone& zone) const {
    auto opt_time = [](const std::optional<TimeMs>& t) { return t ? time::format_utc_ms(*t) : std::string(); };
    // the farm's wall clock with its offset at that instant, to the second: "2026-12-14T08:05:03+07:00"
    auto local = [&zone](const std::optional<TimeMs>& t) {
        if (!t) return std::string();
        const int off = zone.utc_offset_min(time::utc_of_ms(*t));
        const std::string wall = time::format_utc_ms(*t + static_cast<TimeMs>(off) * 60'000).substr(0, 19);
        return wall + utc_offset_text(off);
    };
    auto opt_num = [](const std::optional<double>& v) { return v ? format_grams(*v) : std::string(); };
    std::string header;
    for (const char* const* c = kDoseCsvColumns; *c; ++c) header += (c == kDoseCsvColumns ? "" : ",") + std::string(*c);
    sink(header + "\r\n");
    constexpr std::size_t kChunk = 500;
    std::int64_t after = 0;
    for (;;) {
        Where w;
        add_dose_filter(w, f);
        w.add("id > ?", Where::Value(after));
        // One page per lock: a long export lets dose writes in between pages. Oldest first, and
        // keyed on id, so every row that existed when the export began is written exactly once.
        std::vector<DoseRecord> page = read("doses: export", [&](sql::Db& db) {
            sql::Stmt st(db, std::string("SELECT ") + kDoseColumns + " FROM doses" + w.sql() + " ORDER BY id LIMIT " +
                                 std::to_string(kChunk));
            w.bind(st);
            std::vector<DoseRecord> out;
            while (st.step()) out.push_back(read_dose(st));
            return out;
        });
        std::string text;
        for (const DoseRecord& d : page) {
            // Text from outside the server (config ids, user names, request ids, faults) is defused;
            // numbers and times the server formats itself are written as they are.
            const std::string t[] = {csv_field(std::to_string(d.id)),
                                     csv_field(time::format_utc_ms(d.created_at_ms)),
                                     csv_text_field(d.local_day),
                                     csv_text_field(d.pond),
                                     csv_text_field(d.zone),
                                     csv_text_field(d.dispenser),
                                     csv_text_field(d.bus),
                                     csv_field(std::to_string(d.unit_id)),
                                     csv_field(d.meal_run ? std::to_string(*d.meal_run) : std::string()),
                                     csv_field(format_grams(d.target_g)),
                                     csv_field(opt_num(d.delivered_g)),
                                     csv_field(opt_num(d.error_g)),
                                     csv_text_field(d.controller),
                                     csv_text_field(to_string(d.status)),
                                     csv_text_field(d.fault),
                                     csv_text_field(d.requested_by),
                                     csv_text_field(d.request_id.value_or("")),
                                     csv_field(opt_time(d.sent_at_ms)),
                                     csv_field(opt_time(d.started_at_ms)),
                                     csv_field(opt_time(d.finished_at_ms)),
                                     csv_text_field(d.reason),
                                     csv_field(local(d.created_at_ms)),
                                     csv_field(local(d.started_at_ms)),
                                     csv_field(local(d.finished_at_ms))};
            bool first = true;
            for (const std::string& s : t) {
                if (!first) text += ',';
                text += s;
                first = false;
            }
            text += "\r\n";
        }
        if (!text.empty()) sink(text);
        if (page.size() < kChunk) break;
        after = page.back().id;
    }
}

std::string Store::export_doses_csv(const DoseFilter& f, const time::Zone& zone) const {
    std::string out;
    export_doses_csv(
        f, [&](std::string_view s) { out.append(s); }, zone);
    return out;
}

}  // namespace feeder::store
