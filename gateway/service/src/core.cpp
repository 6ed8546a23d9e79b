// GatewayCore: the farm model, scheduler and dose dispatcher; reads and writes for the API.
#include "feeder/service/core.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include <spdlog/spdlog.h>

#include "feeder/api/token.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

namespace p = feeder::proto;
using api::ApiError;
using api::json;

namespace {

std::int64_t steady_ms() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::steady_clock::now().time_since_epoch())
        .count();
}

TimeMs system_ms() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

farm::UtcTime to_utc_s(TimeMs ms) { return farm::UtcTime{ms / 1000}; }

std::uint16_t controller_code(farm::Controller c) {
    switch (c) {
        case farm::Controller::kP: return p::controller::kP;
        case farm::Controller::kFuzzy: return p::controller::kFuzzy;
        case farm::Controller::kStr: return p::controller::kStr;
    }
    return p::controller::kFuzzy;
}

std::vector<std::string> fault_names(std::uint32_t bits) {
    std::vector<std::string> out;
    for (std::uint32_t b = 0; b < 16; ++b)
        if (bits & (1u << b)) {
            const char* n = p::fault_bits::name(b);
            out.push_back(n ? n : "bit" + std::to_string(b));
        }
    return out;
}

// Faults that stop a unit from dosing (time_unsynced is a notice, not a fault).
constexpr std::uint32_t kBlockingFaults = p::fault_bits::kMask & ~p::fault_bits::kTimeUnsynced;

}  // namespace

// ---- FarmClock -----------------------------------------------------------------------------------

FarmClock::FarmClock() = default;

FarmClock::FarmClock(TimeMs start_ms, double scale)
    : start_ms_(start_ms),
      steady_start_ns_(std::chrono::steady_clock::now().time_since_epoch().count()),
      scale_(scale),
      simulated_(true) {}

FarmClock FarmClock::manual(TimeMs start_ms) {
    FarmClock c;
    c.manual_ = std::make_shared<std::atomic<TimeMs>>(start_ms);
    c.scale_ = 60.0;  // behaves as a fast clock: unfinished doses are re-sent whatever their age
    return c;
}

TimeMs FarmClock::now_ms() const {
    if (manual_) return manual_->load();
    if (!simulated_) return system_ms();
    const auto elapsed_ns = std::chrono::steady_clock::now().time_since_epoch().count() - steady_start_ns_;
    return start_ms_ + static_cast<TimeMs>(static_cast<double>(elapsed_ns) / 1e6 * scale_);
}

// ---- construction, farm model ------------------------------------------------------------------

GatewayCore::GatewayCore(CoreOptions options) : options_(std::move(options)) {
    std::filesystem::create_directories(options_.data_dir);
    store::StoreOptions so;
    so.first_dose_id = std::max<std::int64_t>(1, system_ms() / 1000 - 1'735'689'600);  // s since 2025-01-01
    store_ = store::Store::open((options_.data_dir / "gateway.db").string(), so);
    Lock lock(mu_);
    load_farm_locked();
    // Users of the config are the initial accounts; ones made or revoked through the API stay so.
    const TimeMs now = options_.clock.now_ms();
    for (const auto& u : farm_.users) {
        if (!u.token_hash) continue;
        if (!store_->get_user(u.name)) store_->add_user(u.name, farm::to_string(u.role), *u.token_hash, now);
    }
    // pond pause state and zone estimates survive restarts
    if (auto kv = store_->get_kv("ponds_runtime")) {
        const auto j = json::parse(kv->value_json);
        for (auto it = j.begin(); it != j.end(); ++it)
            ponds_rt_[it.key()] = PondRuntime{it->value("paused", false), it->value("reason", "")};
    }
    if (auto kv = store_->get_kv("zone_estimators")) {
        const auto j = json::parse(kv->value_json);
        for (auto it = j.begin(); it != j.end(); ++it) {
            try {
                estimators_[it.key()] = planner::ZoneEstimator::from_json(*it);
            } catch (const std::exception& e) {
                spdlog::warn("zone estimate of pond {} not loaded ({}); starting from the priors", it.key(), e.what());
            }
        }
    }
    for (const auto& pond : farm_.ponds) estimator_locked(pond.id);
}

GatewayCore::~GatewayCore() = default;

void GatewayCore::load_farm_locked() {
    std::optional<farm::Farm> kept;
    if (!options_.reset_farm) {
        if (auto kv = store_->get_kv("farm")) {
            auto r = farm::load_farm(json::parse(kv->value_json));
            if (r.ok()) kept = std::move(*r.farm);
            else spdlog::error("the farm kept in the store is invalid ({} errors); using {}", r.errors.size(),
                               options_.config_path.string());
        }
    }
    if (kept) {
        spdlog::info("farm '{}': the model as last edited through the API (kept in {}; --reset-farm reloads {})",
                     kept->name, store_->path(), options_.config_path.string());
        apply_farm_locked(std::move(*kept));
        return;
    }
    auto r = farm::load_farm_file(options_.config_path);
    if (!r.ok()) {
        std::string msg = options_.config_path.string() + ": " + std::to_string(r.errors.size()) + " error(s)";
        for (const auto& e : r.errors) msg += "\n  " + farm::to_string(e);
        throw std::runtime_error(msg);
    }
    apply_farm_locked(std::move(*r.farm));
    persist_farm_locked(farm_);
    spdlog::info("farm '{}' loaded from {}", farm_.name, options_.config_path.string());
}

void GatewayCore::apply_farm_locked(farm::Farm f) {
    auto cal = std::make_unique<MealCalendar>(f.timezone);  // throws for an unknown zone, before anything changes
    farm_ = std::move(f);
    calendar_ = std::move(cal);
    for (const auto& pond : farm_.ponds) estimator_locked(pond.id).sync(pond, farm_.policies.zone_model);
}

void GatewayCore::persist_farm_locked(const farm::Farm& f) {
    store_->put_kv("farm", farm::to_json(f).dump(), options_.clock.now_ms());
}

void GatewayCore::persist_runtime_locked() {
    json pr = json::object();
    for (const auto& [id, rt] : ponds_rt_) pr[id] = {{"paused", rt.paused}, {"reason", rt.paused_reason}};
    json ze = json::object();
    for (const auto& [id, est] : estimators_) ze[id] = est.to_json();
    const TimeMs now = options_.clock.now_ms();
    store_->put_kv("ponds_runtime", pr.dump(), now);
    store_->put_kv("zone_estimators", ze.dump(), now);
}

planner::ZoneEstimator& GatewayCore::estimator_locked(const std::string& pond) {
    auto it = estimators_.find(pond);
    const farm::Pond* p = farm_.find_pond(pond);
    if (it == estimators_.end()) {
        if (!p) throw ApiError::not_found("no pond '" + pond + "'");
        it = estimators_.emplace(pond, planner::ZoneEstimator::for_pond(*p, farm_.policies.zone_model)).first;
    } else if (p) {
        it->second.sync(*p, farm_.policies.zone_model);
    }
    return it->second;
}

void GatewayCore::set_link(DoseLink* link) {
    Lock lock(mu_);
    link_ = link;
}

void GatewayCore::set_stream(StreamFn fn) {
    Lock lock(mu_);
    stream_ = std::move(fn);
}

void GatewayCore::emit(Messages& msgs) {
    StreamFn fn;
    {
        Lock lock(mu_);
        fn = stream_;
    }
    if (fn)
        for (const auto& m : msgs) fn(m);
    msgs.clear();
}

const farm::Dispenser* GatewayCore::dispenser_by_address(const std::string& bus, int unit) const {
    for (const auto& d : farm_.dispensers)
        if (d.bus == bus && d.unit_id == unit) return &d;
    return nullptr;
}

std::int64_t GatewayCore::event_locked(store::Severity sev, const std::string& kind, const std::string& text,
                                       std::optional<std::string> pond, std::optional<std::string> dispenser,
                                       std::optional<std::uint32_t> dose, Messages& out) {
    store::NewEvent e;
    e.at_ms = options_.clock.now_ms();
    e.severity = sev;
    e.kind = kind;
    e.text = text;
    e.pond = std::move(pond);
    e.dispenser = std::move(dispenser);
    e.dose = dose;
    const auto rec = store_->add_event(e);
    const auto lvl = sev == store::Severity::kAlarm     ? spdlog::level::err
                     : sev == store::Severity::kWarning ? spdlog::level::warn
                                                        : spdlog::level::info;
    spdlog::log(lvl, "event {}: {}: {}", rec.id, kind, text);
    out.push_back({{"type", "event"}, {"data", event_json(rec)}});
    return rec.id;
}

// ---- start-up and the tick -----------------------------------------------------------------------

void GatewayCore::start() {
    Messages out;
    {
        Lock lock(mu_);
        const TimeMs now = options_.clock.now_ms();
        // Where the scheduler stopped. Meals between then and now were missed while we were down
        // (decide_due applies the policy); on a first start only the look-back counts.
        TimeMs mark = now - options_.first_start_lookback_ms;
        if (auto kv = store_->get_kv("scheduler_mark")) {
            const auto j = json::parse(kv->value_json);
            mark = j.value("checked_ms", mark);
            if (mark > now) {
                spdlog::warn("the clock went back {} s since the last run: meals already past are not run again",
                             (mark - now) / 1000);
                mark = now;
            }
        }
        last_tick_ms_ = mark;

        // Doses an earlier run left unfinished: ask again with the same id (the bridge runs an id
        // once and answers again for one that is over); a very old one is only waited for.
        for (const auto& d : store_->unfinished_doses()) {
            const TimeMs age = now - d.created_at_ms;
            if (age <= options_.resend_max_age_ms || options_.clock.scale() != 1.0) {
                try {
                    send_locked(d);
                    ++doses_resent_;
                    spdlog::info("dose {} ({}, {:.1f} g): {} before the restart, asked again", d.id, d.dispenser,
                                 d.target_g, store::to_string(d.status));
                } catch (const std::exception& e) {
                    spdlog::error("dose {}: re-send failed: {}", d.id, e.what());
                }
            } else {
                watch_[d.id] = DoseWatch{steady_ms(), false, false};
                spdlog::warn("dose {} ({}): {} and {} min old at start-up: waiting for its result, not re-sent",
                             d.id, d.dispenser, store::to_string(d.status), age / 60'000);
            }
        }
        // Meals that were being dosed: create the doses the plan had that were not made yet.
        store::MealFilter mf;
        for (auto st : {store::MealStatus::kPending, store::MealStatus::kRunning}) {
            mf.status = st;
            for (const auto& m : store_->list_meal_runs(mf, 200).items) {
                try {
                    const auto plan = json::parse(m.plan_json);
                    if (now - m.scheduled_at_ms <= options_.resend_max_age_ms || options_.clock.scale() != 1.0)
                        ensure_meal_doses_locked(m.id, plan, m.pond, now, out);
                    finish_meal_if_done_locked(m.id, now, out);
                } catch (const std::exception& e) {
                    spdlog::error("meal run {}: resume failed: {}", m.id, e.what());
                }
            }
        }
        started_ = true;
    }
    emit(out);
}

void GatewayCore::tick() {
    Messages out;
    {
        Lock lock(mu_);
        if (!started_) return;
        const TimeMs now = options_.clock.now_ms();
        try {
            run_due_meals_locked(now, out);
            watch_doses_locked(out);
            refill_check_locked(now, out);
            // the mark moves on at most every 10 s of real time (and after any meal) to spare the disk
            if (now - last_mark_saved_ms_ >= static_cast<TimeMs>(10'000 * options_.clock.scale()) || !out.empty()) {
                store_->put_kv("scheduler_mark", json{{"checked_ms", last_tick_ms_}}.dump(), now);
                last_mark_saved_ms_ = now;
            }
        } catch (const std::exception& e) {
            spdlog::error("scheduler tick: {}", e.what());
        }
    }
    emit(out);
}

void GatewayCore::run_due_meals_locked(TimeMs now, Messages& out) {
    if (now <= last_tick_ms_) {
        last_tick_ms_ = std::min(last_tick_ms_, now);
        return;
    }
    std::vector<MealTime> meals;
    for (const auto& pond : farm_.ponds)
        for (const auto& m : pond.meals) meals.push_back({pond.id, m.id, m.time.minutes});
    const auto due = calendar_->occurrences(meals, last_tick_ms_, now);
    MissedMealPolicy pol;
    pol.catch_up = farm_.policies.missed_meal == farm::MissedMeal::kCatchUp;
    pol.catch_up_window_ms = static_cast<TimeMs>(farm_.policies.catch_up_window_min) * 60'000;
    // "on time" is a few ticks of the farm clock
    pol.on_time_ms = std::max<TimeMs>(120'000, static_cast<TimeMs>(5'000 * options_.clock.scale()));
    if (!due.empty())
        spdlog::debug("scheduler: {} meal(s) due in ({}, {}]", due.size(), format_utc(last_tick_ms_), format_utc(now));
    for (const auto& d : decide_due(due, now, pol)) run_meal_locked(d, now, out);
    last_tick_ms_ = now;
}

planner::PlanInputs GatewayCore::plan_inputs_locked(const std::string& pond_id, TimeMs now) const {
    planner::PlanInputs in;
    in.now = to_utc_s(now);
    in.zone = calendar_->zone();
    // latest water readings of the pond (the planner ignores stale ones and says so)
    for (const char* kind : {"do_mg_l", "temperature_c"}) {
        store::ObservationFilter f;
        f.pond = pond_id;
        f.kind = kind;
        const auto page = store_->list_observations(f, 1);
        if (!page.items.empty()) {
            planner::Reading r{page.items.front().value, to_utc_s(page.items.front().at_ms)};
            if (std::string(kind) == "do_mg_l") in.do_mg_l = r;
            else in.temperature_c = r;
        }
    }
    // the last tray check: the newest tray reading and those of the same round (within 3 h before it)
    {
        store::ObservationFilter f;
        f.pond = pond_id;
        f.kind = "tray_leftover_pct";
        f.from_ms = now - static_cast<TimeMs>(farm_.policies.tray.max_age_h * 3600'000.0);
        const auto items = store_->list_observations(f, 100).items;  // newest first
        if (!items.empty()) {
            planner::TrayCheck tc;
            tc.at = to_utc_s(items.front().at_ms);
            std::set<std::string> zones;
            for (const auto& o : items) {
                if (items.front().at_ms - o.at_ms > 3 * 3600'000LL) break;
                const std::string z = o.zone.value_or("");
                if (!zones.insert(z).second) continue;  // the newest per zone
                tc.trays.push_back({z, o.value});
            }
            in.last_tray_check = tc;
        }
    }
    auto est = estimators_.find(pond_id);
    if (est != estimators_.end()) in.zones = est->second;
    for (const auto* d : farm_.dispensers_in_pond(pond_id)) {
        planner::DispenserStatus a;
        a.enabled = d->enabled;
        auto u = units_.find(d->id);
        if (u != units_.end() && u->second.seen) {
            a.online = u->second.online && u->second.compatible;
            a.faulted = (u->second.fault_bits & kBlockingFaults) != 0 ||
                        u->second.last.live.mode == p::unit_mode::kNotConfigured;
            a.hopper_g = u->second.hopper_g;
        }
        in.dispensers[d->id] = a;
    }
    return in;
}

void GatewayCore::run_meal_locked(const MealDecision& d, TimeMs now, Messages& out) {
    const farm::Pond* pond = farm_.find_pond(d.slot.pond);
    if (!pond) return;
    const auto date = farm::parse_date(d.slot.local_date);
    // the plan of this meal, with the dispensers as they are now
    json plan_meal = json::object();
    double planned_g = 0;
    std::string hold_reason;
    try {
        plan_meal = planner::to_json(
            planner::plan_meal(farm_, pond->id, *date, d.slot.meal, plan_inputs_locked(pond->id, now)));
        planned_g = plan_meal.value("total_g", 0.0);
        if (plan_meal.value("status", "planned") == "held") hold_reason = plan_meal.value("reason", "held");
    } catch (const std::exception& e) {
        hold_reason = std::string("no plan: ") + e.what();
    }

    store::NewMealRun nm;
    nm.pond = pond->id;
    nm.meal = d.slot.meal;
    nm.local_date = d.slot.local_date;
    nm.local_time = format_hh_mm(d.slot.minute_of_day);
    nm.scheduled_at_ms = d.slot.scheduled_ms;
    nm.planned_g = planned_g;
    nm.plan_json = plan_meal.dump();
    nm.now_ms = now;
    const auto claim = store_->claim_meal_run(nm);
    if (!claim.inserted) {
        spdlog::info("meal {} {} {}: already {} (not run again)", pond->id, d.slot.meal, d.slot.local_date,
                     store::to_string(claim.status));
        return;
    }
    const auto& rt = ponds_rt_[pond->id];
    const std::string name = pond->id + " " + d.slot.meal + " (" + nm.local_time + ")";
    auto finish = [&](store::MealStatus st, const std::string& why, store::Severity sev, const char* kind) {
        store_->set_meal_status(claim.id, st, why, now);
        event_locked(sev, kind, "meal " + name + ": " + why, pond->id, std::nullopt, std::nullopt, out);
        if (auto m = store_->get_meal_run(claim.id)) out.push_back({{"type", "meal"}, {"data", meal_json(*m)}});
    };
    if (!d.fire) {
        ++meals_missed_;
        finish(store::MealStatus::kMissed, d.reason, store::Severity::kWarning, "meal_missed");
        return;
    }
    if (rt.paused) {
        ++meals_missed_;
        finish(store::MealStatus::kSkipped, "pond paused" + (rt.paused_reason.empty() ? "" : ": " + rt.paused_reason),
               store::Severity::kInfo, "meal_skipped");
        return;
    }
    if (!hold_reason.empty()) {
        ++meals_held_;
        finish(store::MealStatus::kHeld, hold_reason, store::Severity::kWarning, "meal_held");
        return;
    }
    ++meals_fired_;
    store_->set_meal_status(claim.id, store::MealStatus::kRunning, d.reason, now);
    spdlog::info("meal {}: {:.1f} g {}", name, planned_g, d.reason);
    ensure_meal_doses_locked(claim.id, plan_meal, pond->id, now, out);
    finish_meal_if_done_locked(claim.id, now, out);
    if (auto m = store_->get_meal_run(claim.id)) out.push_back({{"type", "meal"}, {"data", meal_json(*m)}});
}

// Creates the planned doses of a meal that do not exist yet (all of them the first time; the
// rest after a crash between two creations), and sends each.
void GatewayCore::ensure_meal_doses_locked(std::int64_t meal_run, const json& plan_meal, const std::string& pond,
                                           TimeMs now, Messages& out) {
    store::DoseFilter f;
    f.meal_run = meal_run;
    std::map<std::string, int> have;
    for (const auto& d : store_->list_doses(f, 500).items) ++have[d.dispenser];
    for (const auto& a : plan_meal.value("dispensers", json::array())) {
        const std::string id = a.value("dispenser", "");
        const farm::Dispenser* disp = farm_.find_dispenser(id);
        if (!disp) continue;
        const auto doses = a.value("doses", json::array());
        for (std::size_t i = static_cast<std::size_t>(have[id]); i < doses.size(); ++i) {
            store::NewDose nd;
            nd.pond = pond;
            nd.zone = disp->zone;
            nd.dispenser = disp->id;
            nd.bus = disp->bus;
            nd.unit_id = disp->unit_id;
            nd.meal_run = meal_run;
            nd.target_g = doses[i].get<double>();
            nd.controller = farm::to_string(disp->controller);
            nd.requested_by = "scheduler";
            nd.created_at_ms = now;
            nd.local_day = calendar_->local_date(now);
            create_and_send_locked(nd, out);
        }
    }
}

store::DoseRecord GatewayCore::create_and_send_locked(const store::NewDose& nd, Messages& out) {
    auto rec = store_->create_dose(nd);  // durable before anything goes out
    try {
        send_locked(rec);
        ++doses_sent_;
        if (auto r = store_->get_dose(rec.id)) rec = *r;
    } catch (const std::exception& e) {
        // stays pending; the tick sends it again
        event_locked(store::Severity::kWarning, "dose_send_failed",
                     "dose " + std::to_string(rec.id) + " not sent yet: " + e.what(), rec.pond, rec.dispenser, rec.id,
                     out);
    }
    out.push_back({{"type", "dose"}, {"data", dose_json(rec)}});
    return rec;
}

void GatewayCore::send_locked(const store::DoseRecord& d) {
    if (!link_) throw std::runtime_error("no link to the bridges");
    bus::DoseRequest r;
    r.bus = d.bus;
    r.unit = d.unit_id;
    r.dose_id = d.id;
    r.target_mg = static_cast<std::int32_t>(std::lround(d.target_g * 1000.0));
    const auto c = farm::controller_from_string(d.controller);
    r.controller = controller_code(c.value_or(farm::Controller::kFuzzy));
    r.flags = static_cast<std::uint16_t>(1u << 0);  // auto_release: the tray tips the feed into the pond
    link_->send(r);
    store_->mark_sent(d.id, options_.clock.now_ms());
    auto& w = watch_[d.id];
    w.sent_steady_ms = steady_ms();
    w.warned = false;
}

void GatewayCore::watch_doses_locked(Messages& out) {
    const std::int64_t now_steady = steady_ms();
    for (const auto& d : store_->unfinished_doses()) {
        auto it = watch_.find(d.id);
        if (d.status == store::DoseStatus::kPending) {
            // never went out (the link failed): try again every few seconds
            if (it == watch_.end() || now_steady - it->second.sent_steady_ms > 5'000) {
                try {
                    send_locked(d);
                    ++doses_sent_;
                } catch (const std::exception&) {
                    watch_[d.id].sent_steady_ms = now_steady;
                }
            }
            continue;
        }
        if (it == watch_.end()) {
            watch_[d.id] = DoseWatch{now_steady, false, false};
            continue;
        }
        auto& w = it->second;
        if (!w.heard && !w.warned && now_steady - w.sent_steady_ms > options_.dose_answer_timeout_ms) {
            w.warned = true;
            event_locked(store::Severity::kAlarm, "dose_no_answer",
                         "dose " + std::to_string(d.id) + " on " + d.dispenser + ": no word from bridge '" + d.bus +
                             "' for " + std::to_string(options_.dose_answer_timeout_ms / 1000) +
                             " s (is feeder-bridge@" + d.bus + " running and the unit on the line?)",
                         d.pond, d.dispenser, d.id, out);
        }
    }
}

// Ahead of the meals: the rest of today's plan per pond, and an event for each dispenser whose
// hopper will not serve an upcoming meal, once per dispenser, meal and day (every 30 s real).
void GatewayCore::refill_check_locked(TimeMs now, Messages& out) {
    const std::int64_t st = steady_ms();
    if (st - last_refill_check_steady_ms_ < 30'000) return;
    last_refill_check_steady_ms_ = st;
    const std::string today = calendar_->local_date(now);
    for (const auto& pond : farm_.ponds) {
        try {
            const auto plan =
                planner::plan_pond_day(farm_, pond.id, *farm::parse_date(today), plan_inputs_locked(pond.id, now));
            for (const auto& r : plan.refill_requests) {
                const std::string key = today + "/" + r.dispenser + "/" + r.before_meal;
                if (!refills_raised_.insert(key).second) continue;
                char buf[220];
                std::snprintf(buf, sizeof buf, "refill %s before the %s meal: add %.0f g (hopper %s)",
                              r.dispenser.c_str(), r.before_meal.c_str(), r.needed_g,
                              r.hopper_g ? (std::to_string(static_cast<int>(*r.hopper_g)) + " g").c_str() : "unknown");
                event_locked(store::Severity::kWarning, "refill_needed", buf, pond.id, r.dispenser, std::nullopt, out);
            }
        } catch (const std::exception& e) {
            spdlog::warn("refill check of pond {}: {}", pond.id, e.what());
        }
    }
}

void GatewayCore::finish_meal_if_done_locked(std::int64_t meal_run, TimeMs now, Messages& out) {
    auto m = store_->get_meal_run(meal_run);
    if (!m || store::is_final(m->status) || m->status == store::MealStatus::kHeld) return;
    store::DoseFilter f;
    f.meal_run = meal_run;
    const auto doses = store_->list_doses(f, 500).items;
    for (const auto& d : doses)
        if (!store::is_final(d.status)) return;
    int bad = 0;
    for (const auto& d : doses) bad += d.status != store::DoseStatus::kDelivered;
    std::string why;
    char buf[160];
    std::snprintf(buf, sizeof buf, "%zu doses, %.1f g of %.1f g planned", doses.size(), m->delivered_g, m->planned_g);
    why = buf;
    if (bad) why += ", " + std::to_string(bad) + " not delivered";
    if (doses.empty()) why = "nothing to dose (no dispenser could serve it)";
    store_->set_meal_status(meal_run, store::MealStatus::kDone, why, now);
    if (bad || doses.empty())
        event_locked(store::Severity::kWarning, "meal_short", "meal " + m->pond + " " + m->meal + ": " + why, m->pond,
                     std::nullopt, std::nullopt, out);
    if (auto mm = store_->get_meal_run(meal_run)) out.push_back({{"type", "meal"}, {"data", meal_json(*mm)}});
}

// ---- the bridges' reports ------------------------------------------------------------------------

void GatewayCore::on_unit_identity(const bus::UnitIdentityMsg& m) {
    Messages out;
    {
        Lock lock(mu_);
        const auto* d = dispenser_by_address(m.bus, m.unit);
        if (!d) return;
        auto& u = units_[d->id];
        if (u.compatible && !m.compatible)
            event_locked(store::Severity::kAlarm, "unit_incompatible",
                         d->id + " (" + m.bus + " unit " + std::to_string(m.unit) +
                             ") runs firmware of another protocol: it is not dosed; update its firmware",
                         d->pond, d->id, std::nullopt, out);
        u.compatible = m.compatible;
    }
    emit(out);
}

void GatewayCore::on_unit_state(const bus::UnitStateMsg& m) {
    Messages out;
    {
        Lock lock(mu_);
        ++reports_;
        const auto* d = dispenser_by_address(m.bus, m.unit);
        if (!d) return;
        auto& u = units_[d->id];
        const TimeMs now = options_.clock.now_ms();
        const bool was_online = u.online, was_seen = u.seen;
        u.seen = true;
        u.online = m.online;
        u.last = m;
        u.updated_ms = now;
        if (m.online && m.live.hopper_mg >= 0) u.hopper_g = m.live.hopper_mg / 1000.0;
        if (was_seen && was_online && !m.online && !u.offline_event)
            u.offline_event = event_locked(store::Severity::kAlarm, "unit_offline",
                                           d->id + " stopped answering on " + m.bus + " (unit " +
                                               std::to_string(m.unit) + "): check its power and the RS-485 line",
                                           d->pond, d->id, std::nullopt, out);
        if (m.online && u.offline_event) {
            store_->clear_event(*u.offline_event, now);
            if (auto e = store_->get_event(*u.offline_event)) out.push_back({{"type", "event"}, {"data", event_json(*e)}});
            u.offline_event.reset();
            event_locked(store::Severity::kInfo, "unit_online", d->id + " answers again", d->pond, d->id,
                         std::nullopt, out);
        }
        if (m.online) {
            const std::uint32_t bits = m.live.fault_bits & kBlockingFaults;
            if (bits != (u.fault_bits & kBlockingFaults)) {
                if (u.fault_event) {
                    store_->clear_event(*u.fault_event, now);
                    if (auto e = store_->get_event(*u.fault_event))
                        out.push_back({{"type", "event"}, {"data", event_json(*e)}});
                    u.fault_event.reset();
                }
                if (bits) {
                    std::string names;
                    for (const auto& n : fault_names(bits)) names += (names.empty() ? "" : ", ") + n;
                    u.fault_event = event_locked(store::Severity::kAlarm, "unit_fault",
                                                 d->id + " reports " + names + ": it will not dose until cleared",
                                                 d->pond, d->id, std::nullopt, out);
                } else {
                    event_locked(store::Severity::kInfo, "unit_fault_cleared", d->id + ": faults cleared", d->pond,
                                 d->id, std::nullopt, out);
                }
            }
            u.fault_bits = m.live.fault_bits;
        }
        // The trend history: the store keeps one row per period of farm time; at least 10 s of real
        // time apart as well, so a simulated clock does not turn it into a write per poll.
        const std::int64_t st = steady_ms();
        if (st - u.sampled_steady_ms >= 10'000 &&
            store_->maybe_record_state(d->id, now, u.hopper_g,
                                       m.online ? std::optional<double>(m.live.mass_filtered_mg / 1000.0)
                                                : std::nullopt,
                                       m.online))
            u.sampled_steady_ms = st;
        // Live stream: at once when something an operator sees changes, else at most 2 per second
        // per unit (the mass of a running dose moves smoothly; 5 Hz per unit to every browser is waste).
        const bool changed = m.online != u.streamed_online || m.live.mode != u.streamed_mode ||
                             m.live.dose_state != u.streamed_dose_state || m.live.fault_bits != u.streamed_faults;
        if (changed || st - u.streamed_steady_ms >= 500) {
            u.streamed_steady_ms = st;
            u.streamed_online = m.online;
            u.streamed_mode = m.live.mode;
            u.streamed_dose_state = m.live.dose_state;
            u.streamed_faults = m.live.fault_bits;
            out.push_back({{"type", "unit_state"}, {"data", dispenser_json_locked(*d)}});
        }
    }
    emit(out);
}

void GatewayCore::on_dose_progress(const bus::DoseProgressMsg& m) {
    Messages out;
    {
        Lock lock(mu_);
        ++reports_;
        auto rec = store_->get_dose(m.dose_id);
        if (!rec || rec->bus != m.bus || rec->unit_id != m.unit) return;  // not one of ours
        auto& w = watch_[m.dose_id];
        w.heard = true;
        if (store::is_final(rec->status)) return;
        // each write is an fsync: mark running once, keep the mass so far every 2 s (the result
        // has the final figure; this is for a meal's "delivered so far" and a crash's record)
        if (!w.running_marked) {
            store_->mark_running(m.dose_id, options_.clock.now_ms());
            w.running_marked = true;
        }
        const std::int64_t st = steady_ms();
        if (st - w.progress_saved_steady_ms >= 2'000) {
            store_->update_progress(m.dose_id, m.delivered_mg / 1000.0);
            w.progress_saved_steady_ms = st;
        }
        const char* state_name = p::dose_state::name(m.dose_state);
        auto& u = units_[rec->dispenser];
        u.dose_id = m.dose_id;
        u.progress_pct = m.progress;
        u.dose_status = "running";
        out.push_back({{"type", "dose_progress"},
                       {"data",
                        {{"dose", m.dose_id},
                         {"dose_id", m.dose_id},
                         {"mass_g", m.delivered_mg / 1000.0},
                         {"dose_state", state_name ? state_name : "?"},
                         {"dispenser", rec->dispenser},
                         {"pond", rec->pond},
                         {"zone", rec->zone},
                         {"target_g", rec->target_g},
                         {"delivered_g", m.delivered_mg / 1000.0},
                         {"progress_pct", m.progress},
                         {"state", state_name ? state_name : "?"},
                         {"elapsed_s", m.elapsed_ds / 10.0},
                         {"at", format_utc(options_.clock.now_ms())}}}});
    }
    emit(out);
}

void GatewayCore::on_dose_result(const bus::DoseResultMsg& m) {
    Messages out;
    {
        Lock lock(mu_);
        ++reports_;
        auto rec = store_->get_dose(m.dose_id);
        if (!rec || rec->bus != m.bus || rec->unit_id != m.unit) {
            spdlog::debug("result of dose {} on {} unit {}: not one of ours", m.dose_id, m.bus, m.unit);
            return;
        }
        watch_[m.dose_id].heard = true;
        store::DoseResult r;
        switch (m.status) {
            case p::dose_status::kDelivered: r.status = store::DoseStatus::kDelivered; break;
            case p::dose_status::kAborted: r.status = store::DoseStatus::kAborted; break;
            default: r.status = store::DoseStatus::kFailed; break;
        }
        // a bridge-side end (rejected, cancelled) has no journal entry and measured nothing
        if (m.journal_sequence != 0 || m.delivered_mg != 0) r.delivered_g = m.delivered_mg / 1000.0;
        else r.delivered_g = 0.0;
        const char* fault = m.fault ? p::fault_code::name(m.fault) : nullptr;
        r.fault = fault ? fault : (m.fault ? "fault" + std::to_string(m.fault) : "");
        if (m.journal_sequence == 0 && r.status == store::DoseStatus::kFailed && r.fault.empty())
            r.fault = m.outcome.empty() ? "refused_by_bridge" : m.outcome;
        r.finished_at_ms = options_.clock.now_ms();
        const auto c = store_->complete_dose(m.dose_id, r);
        watch_.erase(m.dose_id);
        if (!c.changed()) return;
        ++doses_final_;
        if (r.status != store::DoseStatus::kDelivered) {
            char buf[200];
            std::snprintf(buf, sizeof buf, "dose %u on %s %s: %.1f g of %.1f g (%s)", m.dose_id, rec->dispenser.c_str(),
                          store::to_string(r.status), r.delivered_g.value_or(0), rec->target_g,
                          r.fault.empty() ? "no fault code" : r.fault.c_str());
            event_locked(store::Severity::kAlarm, "dose_" + std::string(store::to_string(r.status)), buf, rec->pond,
                         rec->dispenser, m.dose_id, out);
        }
        // the hopper lost what was delivered; the unit's own figure replaces this at its next poll
        auto& u = units_[rec->dispenser];
        if (u.hopper_g && r.delivered_g) u.hopper_g = std::max(0.0, *u.hopper_g - *r.delivered_g);
        u.dose_id = m.dose_id;
        u.dose_status = store::to_string(r.status);
        if (rec->target_g > 0 && r.delivered_g) u.progress_pct = std::min(100.0, 100.0 * *r.delivered_g / rec->target_g);
        if (const auto* d = farm_.find_dispenser(rec->dispenser))
            out.push_back({{"type", "unit_state"}, {"data", dispenser_json_locked(*d)}});
        out.push_back({{"type", "dose"}, {"data", dose_json(c.dose)}});
        if (c.dose.meal_run) finish_meal_if_done_locked(*c.dose.meal_run, options_.clock.now_ms(), out);
    }
    emit(out);
}

void GatewayCore::on_bus_health(const bus::BusHealthMsg& m) {
    Lock lock(mu_);
    bus_health_[m.bus] = m;
}

void GatewayCore::on_event(const bus::BridgeEvent&) {}

}  // namespace feeder::service
