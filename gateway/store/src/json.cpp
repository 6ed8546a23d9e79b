// JSON forms of the store's rows, matching the shapes documented in gateway/api service.hpp.
#include "feeder/store/json.hpp"

#include "feeder/time/time.hpp"

namespace feeder::store {

namespace {
template <class T>
nlohmann::json opt(const std::optional<T>& v) {
    return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
}
nlohmann::json opt_time(const std::optional<TimeMs>& t) {
    return t ? nlohmann::json(time::format_utc_ms(*t)) : nlohmann::json(nullptr);
}
}  // namespace

void to_json(nlohmann::json& j, const DoseRecord& d) {
    j = {{"id", d.id},
         {"pond", d.pond},
         {"zone", d.zone},
         {"dispenser", d.dispenser},
         {"meal", opt(d.meal_run)},
         {"target_g", d.target_g},
         {"delivered_g", opt(d.delivered_g)},
         {"error_g", opt(d.error_g)},
         {"controller", d.controller},
         {"status", to_string(d.status)},
         {"fault", d.fault.empty() ? nlohmann::json(nullptr) : nlohmann::json(d.fault)},
         {"reason", d.reason.empty() ? nlohmann::json(nullptr) : nlohmann::json(d.reason)},
         {"requested_by", d.requested_by},
         {"started_by", d.started_by},
         {"created_at", time::format_utc_ms(d.created_at_ms)},
         {"started_at", opt_time(d.started_at_ms)},
         {"finished_at", opt_time(d.finished_at_ms)}};
}

void to_json(nlohmann::json& j, const MealRunRecord& m) {
    j = {{"id", m.id},
         {"pond", m.pond},
         {"meal", m.meal},
         {"date", m.local_date},
         {"time", m.local_time},
         {"status", to_string(m.status)},
         {"reason", m.reason},
         {"planned_g", m.planned_g},
         {"delivered_g", m.delivered_g},
         {"short_g", opt(m.short_g)},
         {"doses", m.dose_ids},
         {"started_at", opt_time(m.started_at_ms)},
         {"finished_at", opt_time(m.finished_at_ms)}};
}

void to_json(nlohmann::json& j, const ObservationRecord& o) {
    j = {{"id", o.id},         {"pond", o.pond},   {"zone", opt(o.zone)},
         {"kind", o.kind},     {"value", o.value}, {"at", time::format_utc_ms(o.at_ms)},
         {"source", o.source}, {"by", o.by}};
}

void to_json(nlohmann::json& j, const SamplingRecord& s) {
    j = {{"id", s.id},       {"pond", s.pond},   {"at", time::format_utc_ms(s.at_ms)},
         {"count", s.count}, {"abw_g", s.abw_g}, {"by", s.by}};  // local_day is the store's, not the API's
}

void to_json(nlohmann::json& j, const EventRecord& e) {
    j = {{"id", e.id},
         {"at", time::format_utc_ms(e.at_ms)},
         {"severity", to_string(e.severity)},
         {"kind", e.kind},
         {"pond", opt(e.pond)},
         {"dispenser", opt(e.dispenser)},
         {"dose", opt(e.dose)},
         {"text", e.text},
         {"active", e.active},
         {"acked_by", opt(e.acked_by)},
         {"acked_at", opt_time(e.acked_at_ms)}};
}

void to_json(nlohmann::json& j, const AuditRecord& a) {
    j = {{"id", a.id},
         {"at", time::format_utc_ms(a.at_ms)},
         {"user", a.user},
         {"role", a.role},
         {"method", a.method},
         {"path", a.path},
         {"status", a.status},
         {"summary", a.summary},
         {"address", a.address},
         {"repeats", a.repeats},
         {"last_at", opt_time(a.last_at_ms)}};
}

void to_json(nlohmann::json& j, const UserRecord& u) {
    j = {{"name", u.name}, {"role", u.role}, {"created_at", time::format_utc_ms(u.created_at_ms)}};
}

void to_json(nlohmann::json& j, const FeedRow& r) {
    j = {{"day", r.day}, {"pond", r.pond}, {"delivered_g", r.delivered_g}, {"doses", r.doses}};
    if (r.zone) j["zone"] = *r.zone;
}

void to_json(nlohmann::json& j, const FcrRow& r) {
    j = {{"pond", r.pond}, {"from", r.from_day},  // the API's FCR report speaks farm-local days
         {"to", r.to_day}, {"feed_g", r.feed_g}, {"biomass_gain_g", r.biomass_gain_g}, {"fcr", opt(r.fcr)}};
    if (!r.reason.empty()) j["reason"] = r.reason;
}

}  // namespace feeder::store
