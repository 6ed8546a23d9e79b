// MealScheduler: due meals, claims, planning, holds and pauses, refill requests, meal completion.
#include "feeder/service/meal_scheduler.hpp"

#include <algorithm>
#include <cstdio>

#include <spdlog/spdlog.h>

#include "feeder/service/meal_outcome.hpp"
#include "feeder/store/json.hpp"

namespace feeder::service {

using api::json;

namespace {

farm::UtcTime to_utc_s(TimeMs ms) { return farm::UtcTime{ms / 1000}; }

// A meal run's record says the meal was handed to the lines ahead (issue 20), with its terms.
std::optional<json> handover_of(const store::MealRunRecord& m) {
    try {
        const json j = json::parse(m.plan_json);
        if (auto h = j.find("handover"); h != j.end() && h->is_object()) return *h;
    } catch (const std::exception&) {  // an old or empty record
    }
    return std::nullopt;
}

// The reason a handed-over meal left to the line starts with: a restart keeps its doses held back.
constexpr const char* kLeftToLine = "left to the line";

// A meal left to the line whose doses no bridge reported on is ended this long (farm time) after its
// window, and not before this gateway has run Options::line_report_wait_real_ms. The line starts no
// dose after the window and a dose runs at most its max_duration_s (1200 s by default), so 30 min is
// past every dose a line could still be running; a bridge's results reach a gateway that (re)joins
// DDS within a few seconds (DoseResult is transient-local), so the default 60 s real is ten times that.
constexpr TimeMs kLineReportWaitFarmMs = 30 * 60'000;
constexpr const char* kNoLineReport = "no_line_report";

// The dispenser shares of a meal run's kept plan (the record planner::to_json(PlannedMeal) wrote).
std::vector<planner::DispenserShare> shares_of_record(const json& plan) {
    std::vector<planner::DispenserShare> out;
    const auto list = plan.find("dispensers");
    if (list == plan.end() || !list->is_array()) return out;
    for (const auto& a : *list) {
        planner::DispenserShare s;
        s.dispenser = a.value("dispenser", "");
        s.zone = a.value("zone", "");
        s.mass_g = a.value("mass_g", 0.0);
        if (auto d = a.find("doses"); d != a.end() && d->is_array()) s.doses_g = d->get<std::vector<double>>();
        out.push_back(std::move(s));
    }
    return out;
}

}  // namespace

MealScheduler::MealScheduler(store::Store& store, const FarmClock& clock, FarmEditor& editor, LiveUnits& units,
                             DoseDispatcher& dispatcher, Options o)
    : store_(store), clock_(clock), editor_(editor), units_(units), dispatcher_(dispatcher), opt_(o) {
    // pond pause state survives restarts
    auto rts = std::make_shared<PondRuntimes>();
    if (auto kv = store_.get_kv("ponds_runtime")) {
        const auto j = json::parse(kv->value_json);
        for (auto it = j.begin(); it != j.end(); ++it) {
            PondRuntime rt{it->value("paused", false), it->value("reason", ""), std::nullopt};
            if (auto u = it->find("until"); u != it->end() && u->is_number_integer())
                rt.paused_until_ms = u->get<TimeMs>();
            (*rts)[it.key()] = rt;
        }
    }
    std::atomic_store(&ponds_rt_, std::shared_ptr<const PondRuntimes>(std::move(rts)));
}

// Writes the switches as they are now (not as a caller left them): persists run one at a time under persist_mu_,
// each with the newest copy, so the last one stored is never older than the last change. Without mu_ held: a
// pause waits for no other reader or writer of the switches while the store commits.
void MealScheduler::persist_runtime() {
    std::lock_guard<std::mutex> p(persist_mu_);
    const auto rts = std::atomic_load(&ponds_rt_);
    json pr = json::object();
    for (const auto& [id, rt] : *rts) {
        pr[id] = {{"paused", rt.paused}, {"reason", rt.paused_reason}};
        if (rt.paused_until_ms) pr[id]["until"] = *rt.paused_until_ms;
    }
    store_.put_kv("ponds_runtime", pr.dump(), clock_.now_ms());
}

PondRuntime MealScheduler::runtime(const std::string& pond) const {
    const auto rts = std::atomic_load(&ponds_rt_);  // no lock: a tick reads while a pause is written
    auto it = rts->find(pond);
    return it == rts->end() ? PondRuntime{} : it->second;
}

template <class F>
bool MealScheduler::change_runtimes(F&& change) {
    bool changed = false;
    {
        Lock lock(mu_);  // the writers of the switches, one at a time; held for a copy, never for I/O
        auto next = std::make_shared<PondRuntimes>(*std::atomic_load(&ponds_rt_));
        changed = change(*next);
        if (changed) std::atomic_store(&ponds_rt_, std::shared_ptr<const PondRuntimes>(std::move(next)));
    }
    if (changed) persist_runtime();
    return changed;
}

bool MealScheduler::set_paused(const std::string& pond, bool paused, const std::string& reason,
                               std::optional<TimeMs> until_ms) {
    return change_runtimes([&](PondRuntimes& rts) {
        auto& rt = rts[pond];
        // pausing a paused pond again with an end time sets (or moves) that end: the operator's latest word
        if (rt.paused == paused && !(paused && until_ms && until_ms != rt.paused_until_ms)) return false;
        rt.paused = paused;
        rt.paused_reason = paused ? reason : "";
        rt.paused_until_ms = paused ? until_ms : std::nullopt;
        return true;
    });
}

std::vector<std::pair<std::string, PondRuntime>> MealScheduler::resume_due(TimeMs now_ms) {
    std::vector<std::pair<std::string, PondRuntime>> out;
    const auto due = [&](const PondRuntime& rt) {
        return rt.paused && rt.paused_until_ms && *rt.paused_until_ms <= now_ms;
    };
    {
        // every tick asks: a look without the writers' lock when nothing is due (the usual case)
        const auto rts = std::atomic_load(&ponds_rt_);
        if (std::none_of(rts->begin(), rts->end(), [&](const auto& kv) { return due(kv.second); })) return out;
    }
    change_runtimes([&](PondRuntimes& rts) {
        for (auto& [id, rt] : rts) {
            if (!due(rt)) continue;
            out.emplace_back(id, rt);
            rt = PondRuntime{};
        }
        return !out.empty();
    });
    return out;
}

std::vector<std::string> MealScheduler::pause_all(const farm::Farm& farm, const std::string& reason) {
    std::vector<std::string> paused;
    change_runtimes([&](PondRuntimes& rts) {
        for (const auto& p : farm.ponds) {
            auto& rt = rts[p.id];
            if (!rt.paused) {
                rt.paused = true;
                rt.paused_reason = reason;
                paused.push_back(p.id);
            } else if (rt.paused_until_ms) {
                // a stop-all outranks an operator's timed pause: nothing resumes by itself after it
                rt.paused_until_ms.reset();
                rt.paused_reason = reason;
            }
        }
        return true;  // stored even when nothing changed, as before: the stop-all's word is on disk
    });
    return paused;
}

void MealScheduler::start(Outbox& out) {
    Lock run(run_mu_);
    const TimeMs now = clock_.now_ms();
    // Where the scheduler stopped. Meals between then and now were missed while we were down
    // (decide_due applies the policy); on a first start only the look-back counts.
    TimeMs mark = now - opt_.first_start_lookback_ms;
    if (auto kv = store_.get_kv("scheduler_mark")) {
        const auto j = json::parse(kv->value_json);
        mark = j.value("checked_ms", mark);
        if (mark > now) {
            spdlog::warn("the clock went back {} s since the last run: meals already past are not run again",
                         (mark - now) / 1000);
            mark = now;
        }
    }
    last_tick_ms_ = mark;
    running_since_ms_ = now;
    started_steady_ms_ = steady_ms();  // the hand-over's and the line watch's waits count from here
    // Meals that were being dosed: create the doses the plan had that were not made yet.
    const auto s = editor_.snapshot();
    store::MealFilter mf;
    for (auto st : {store::MealStatus::kPending, store::MealStatus::kRunning}) {
        mf.status = st;
        for (const auto& m : store_.list_meal_runs(mf, 200).items) {
            if (handover_of(m) && (m.status == store::MealStatus::kPending || m.reason.rfind(kLeftToLine, 0) == 0)) {
                finish_locked(m.id, now, out);  // its time comes (run_due_meals), or the line's results do
                continue;
            }
            try {
                if (now - m.scheduled_at_ms <= opt_.resend_max_age_ms || clock_.scale() != 1.0)
                    dispatcher_.send_meal_doses(m.id, shares_of_record(json::parse(m.plan_json)), *s.farm, m.pond,
                                                s.calendar->local_date(now), now, out);
                finish_locked(m.id, now, out);
            } catch (const std::exception& e) {
                spdlog::error("meal run {}: resume failed: {}", m.id, e.what());
            }
        }
    }
    started_ = true;
}

void MealScheduler::tick(Outbox& out) {
    Lock run(run_mu_);
    if (!started_) return;
    const TimeMs now = clock_.now_ms();
    try {
        const auto s = editor_.snapshot();
        run_due_meals(s, now, out);
        hand_over(s, now, out);
        end_unreported_line_meals(now, out);
        refill_check(s, now, out);
        // the mark moves on at most every 10 s of real time (and after any meal) to spare the disk
        if (now - last_mark_saved_ms_ >= static_cast<TimeMs>(10'000 * clock_.scale()) || !out.empty()) {
            store_.put_kv("scheduler_mark", json{{"checked_ms", last_tick_ms_}}.dump(), now);
            last_mark_saved_ms_ = now;
        }
    } catch (const std::exception& e) {
        spdlog::error("scheduler tick: {}", e.what());
    }
}

void MealScheduler::run_due_meals(const FarmEditor::Snapshot& s, TimeMs now, Outbox& out) {
    if (now <= last_tick_ms_) {
        last_tick_ms_ = std::min(last_tick_ms_, now);
        return;
    }
    const farm::Farm& farm = *s.farm;
    std::vector<MealTime> meals;
    for (const auto& pond : farm.ponds)
        for (const auto& m : pond.meals) meals.push_back({pond.id, m.id, m.time.minutes});
    const auto due = s.calendar->occurrences(meals, last_tick_ms_, now);
    MissedMealPolicy pol;
    pol.catch_up = farm.policies.missed_meal == farm::MissedMeal::kCatchUp;
    pol.catch_up_window_ms = static_cast<TimeMs>(farm.policies.catch_up_window_min) * 60'000;
    // "on time" is a few ticks of the farm clock
    pol.on_time_ms = std::max<TimeMs>(120'000, static_cast<TimeMs>(5'000 * clock_.scale()));
    // a meal due since the start that a starved tick finds late is still fed within the catch-up window
    pol.running_since_ms = running_since_ms_;
    pol.late_tick_window_ms = pol.catch_up_window_ms;
    if (!due.empty())
        spdlog::debug("scheduler: {} meal(s) due in ({}, {}]", due.size(), format_utc(last_tick_ms_), format_utc(now));
    for (const auto& d : decide_due(due, now, pol)) run_meal(s, d, now, out);
    last_tick_ms_ = now;
}

planner::PlanInputs MealScheduler::plan_inputs(const farm::Farm& farm, const MealCalendar& cal,
                                               const std::string& pond_id, TimeMs now) const {
    planner::PlanInputs in;
    in.now = to_utc_s(now);
    in.zone = cal.zone();
    // latest water readings of the pond (the planner ignores stale ones and says so)
    for (const char* kind : {"do_mg_l", "temperature_c"}) {
        store::ObservationFilter f;
        f.pond = pond_id;
        f.kind = kind;
        const auto page = store_.list_observations(f, 1);
        if (!page.items.empty()) {
            planner::Reading r{page.items.front().value, to_utc_s(page.items.front().at_ms)};
            if (std::string(kind) == "do_mg_l")
                in.do_mg_l = r;
            else
                in.temperature_c = r;
        }
    }
    // the last tray check: the newest tray reading and those of the same round (within 3 h before it)
    {
        store::ObservationFilter f;
        f.pond = pond_id;
        f.kind = "tray_leftover_pct";
        f.from_ms = now - static_cast<TimeMs>(farm.policies.tray.max_age_h * 3600'000.0);
        const auto items = store_.list_observations(f, 100).items;  // newest first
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
    if (auto est = editor_.estimator(pond_id)) in.zones = std::move(*est);
    in.dispensers = units_.availability(farm, pond_id);
    // a unit in the middle of its commissioning is not the meal's: its line and its tray are taken
    if (out_of_service_)
        for (auto& [id, a] : in.dispensers)
            if (out_of_service_(id)) a.enabled = false;
    return in;
}

planner::Plan MealScheduler::preview(const farm::Farm& farm, const std::string& pond, const farm::Date& date) const {
    const auto s = editor_.snapshot();
    const TimeMs now = clock_.now_ms();
    return planner::plan_pond_day(farm, pond, date, plan_inputs(farm, *s.calendar, pond, now));
}

void MealScheduler::run_meal(const FarmEditor::Snapshot& s, const MealDecision& d, TimeMs now, Outbox& out) {
    const farm::Farm& farm = *s.farm;
    const farm::Pond* pond = farm.find_pond(d.slot.pond);
    if (!pond) return;
    const auto date = farm::parse_date(d.slot.local_date);
    // the plan of this meal, with the dispensers as they are now
    std::optional<planner::PlannedMeal> plan;
    std::string hold_reason;
    try {
        auto in = plan_inputs(farm, *s.calendar, pond->id, now);
        in.make_up_g = make_up_asked(farm, *pond, d.slot);
        if (in.make_up_g > 0) in.delivered_today_g = store_.day_delivered(pond->id, d.slot.local_date).total_g;
        plan = planner::plan_meal(farm, pond->id, *date, d.slot.meal, in);
        if (plan->status == planner::MealStatus::kHeld) hold_reason = plan->reason.empty() ? "held" : plan->reason;
    } catch (const std::exception& e) {
        hold_reason = std::string("no plan: ") + e.what();
    }

    store::NewMealRun nm;
    nm.pond = pond->id;
    nm.meal = d.slot.meal;
    nm.local_date = d.slot.local_date;
    nm.local_time = format_hh_mm(d.slot.minute_of_day);
    nm.scheduled_at_ms = d.slot.scheduled_ms;
    nm.planned_g = plan ? plan->allocation.total_g : 0.0;
    nm.plan_json = plan ? planner::to_json(*plan).dump() : "{}";  // the meal run's record
    nm.now_ms = now;
    const auto claim = store_.claim_meal_run(nm);
    if (!claim.inserted && claim.status == store::MealStatus::kPending) {
        if (auto run = store_.get_meal_run(claim.id); run && handover_of(*run)) {
            run_handed_meal(s, d, *run, hold_reason, now, out);
            return;
        }
    }
    if (!claim.inserted) {
        spdlog::info("meal {} {} {}: already {} (not run again)", pond->id, d.slot.meal, d.slot.local_date,
                     store::to_string(claim.status));
        return;
    }
    const PondRuntime rt = runtime(pond->id);
    const std::string name = pond->id + " " + d.slot.meal + " (" + nm.local_time + ")";
    const std::string meal_key = pond->id + "/" + d.slot.meal + "/" + d.slot.local_date;
    const auto tell_lines = [&](const char* decision) { this->tell_lines(meal_key, decision); };
    auto finish = [&](store::MealStatus st, const std::string& why, store::Severity sev, const char* kind) {
        tell_lines(st == store::MealStatus::kMissed    ? "missed"
                   : st == store::MealStatus::kSkipped ? "skipped"
                                                       : "held");
        store_.set_meal_status(claim.id, st, why, now);
        raise_event(store_, clock_.now_ms(), sev, kind, "meal " + name + ": " + why, pond->id, std::nullopt,
                    std::nullopt, out);
        if (auto m = store_.get_meal_run(claim.id)) out.push(MealMessage{*m});
    };
    if (!d.fire) {
        ++missed_;
        finish(store::MealStatus::kMissed, d.reason, store::Severity::kWarning, "meal_missed");
        return;
    }
    if (rt.paused) {
        ++missed_;
        finish(store::MealStatus::kSkipped, "pond paused" + (rt.paused_reason.empty() ? "" : ": " + rt.paused_reason),
               store::Severity::kInfo, "meal_skipped");
        return;
    }
    if (!hold_reason.empty()) {
        ++held_;
        finish(store::MealStatus::kHeld, hold_reason, store::Severity::kWarning, "meal_held");
        return;
    }
    ++fired_;
    tell_lines("fed");
    store_.set_meal_status(claim.id, store::MealStatus::kRunning,
                           plan->make_up_reason.empty() ? d.reason : d.reason + "; " + plan->make_up_reason, now);
    spdlog::info("meal {}: {:.1f} g {}", name, nm.planned_g, d.reason);
    dispatcher_.send_meal_doses(claim.id, plan->allocation.dispensers, farm, pond->id, s.calendar->local_date(now), now,
                                out);
    finish_locked(claim.id, now, out);
    if (auto m = store_.get_meal_run(claim.id)) out.push(MealMessage{*m});
}

// The make-up the policy asks for this meal: what the pond's previous meal of the day did not deliver, when it
// ended short, stopped or missed (not skipped: an operator's pause is a decision not to feed; not held: the
// planner's); under "window" only when this meal begins within make_up_window_min of it. Under "none" it is
// still asked, so that the plan says it was not made up. planner::cap_make_up caps it.
const farm::Meal* MealScheduler::previous_meal(const farm::Pond& pond, const std::string& meal_id) {
    const farm::Meal* prev = nullptr;
    int this_min = -1;
    for (const auto& m : pond.meals)
        if (m.id == meal_id) this_min = m.time.minutes;
    for (const auto& m : pond.meals)
        if (m.time.minutes < this_min && (!prev || m.time.minutes > prev->time.minutes)) prev = &m;
    return prev;
}

bool MealScheduler::previous_meal_open(const farm::Farm& farm, const MealSlot& slot) const {
    const farm::Pond* pond = farm.find_pond(slot.pond);
    if (!pond) return false;
    const farm::Meal* prev = previous_meal(*pond, slot.meal);
    if (!prev) return false;  // the day's first meal: nothing is carried over midnight
    const auto run = store_.find_meal_run(pond->id, prev->id, slot.local_date);
    return !run || run->status == store::MealStatus::kPending || run->status == store::MealStatus::kRunning;
}

double MealScheduler::make_up_asked(const farm::Farm& farm, const farm::Pond& pond, const MealSlot& slot) const {
    const farm::Meal* prev = previous_meal(pond, slot.meal);
    int this_min = -1;
    for (const auto& m : pond.meals)
        if (m.id == slot.meal) this_min = m.time.minutes;
    if (!prev) return 0;  // the first meal of the day: a shortfall is not carried over midnight
    const auto run = store_.find_meal_run(pond.id, prev->id, slot.local_date);
    if (!run || !run->short_g) return 0;
    if (run->status != store::MealStatus::kShort && run->status != store::MealStatus::kStopped &&
        run->status != store::MealStatus::kMissed)
        return 0;
    if (farm.policies.make_up == farm::MakeUp::kWindow &&
        this_min - prev->time.minutes > farm.policies.make_up_window_min)
        return 0;
    return *run->short_g;
}

// Ahead of the meals: the rest of today's plan per pond, and an event for each dispenser whose
// hopper will not serve an upcoming meal, once per dispenser, meal and day (every 30 s real).
void MealScheduler::refill_check(const FarmEditor::Snapshot& s, TimeMs now, Outbox& out) {
    const std::int64_t st = steady_ms();
    if (st - last_refill_check_steady_ms_ < 30'000) return;
    last_refill_check_steady_ms_ = st;
    const std::string today = s.calendar->local_date(now);
    for (const auto& pond : s.farm->ponds) {
        try {
            const auto plan = planner::plan_pond_day(*s.farm, pond.id, *farm::parse_date(today),
                                                     plan_inputs(*s.farm, *s.calendar, pond.id, now));
            for (const auto& r : plan.refill_requests) {
                const std::string key = today + "/" + r.dispenser + "/" + r.before_meal;
                if (!refills_raised_.insert(key).second) continue;
                char buf[220];
                std::snprintf(buf, sizeof buf, "refill %s before the %s meal: add %.0f g (hopper %s)",
                              r.dispenser.c_str(), r.before_meal.c_str(), r.needed_g,
                              r.hopper_g ? (std::to_string(static_cast<int>(*r.hopper_g)) + " g").c_str() : "unknown");
                raise_event(store_, clock_.now_ms(), store::Severity::kWarning, "refill_needed", buf, pond.id,
                            r.dispenser, std::nullopt, out);
            }
        } catch (const std::exception& e) {
            spdlog::warn("refill check of pond {}: {}", pond.id, e.what());
        }
    }
}

void MealScheduler::finish_meal_if_done(std::int64_t meal_run, Outbox& out) {
    Lock run(run_mu_);
    finish_locked(meal_run, clock_.now_ms(), out, true);
}

void MealScheduler::set_deliver(Deliver deliver) {
    Lock run(run_mu_);
    deliver_ = std::move(deliver);
}

void MealScheduler::finish_locked(std::int64_t meal_run, TimeMs now, Outbox& out, bool queued) {
    {
        std::lock_guard<std::mutex> g(finishing_mu_);
        if (finishing_.count(meal_run)) return;  // its outcome is on its way to the disk
    }
    auto m = store_.get_meal_run(meal_run);
    if (!m || store::is_final(m->status) || m->status == store::MealStatus::kHeld) return;
    store::DoseFilter f;
    f.meal_run = meal_run;
    const auto doses = store_.list_doses(f, 500).items;
    // stop-all pauses every pond with its reason ("stop-all: ... (user)"): that is who stopped the meal
    const PondRuntime rt = runtime(m->pond);
    const bool by_stop_all = rt.paused && rt.paused_reason.rfind("stop-all", 0) == 0;
    const auto o = meal_outcome(m->planned_g, doses, by_stop_all ? rt.paused_reason : std::string());
    if (!o) return;
    std::string why = o->reason;
    if (std::any_of(doses.begin(), doses.end(), [](const store::DoseRecord& x) { return x.started_by == "line"; }))
        why += " (fed by the line while the gateway was away)";
    if (const auto n = std::count_if(doses.begin(), doses.end(),
                                     [](const store::DoseRecord& x) { return x.fault == kNoLineReport; })) {
        why += " (left to the line: no bridge reported on " + std::to_string(n) + " of its " +
               std::to_string(doses.size()) +
               " doses by the end of its window + 30 min; they are recorded lost, a late report replaces that)";
    }
    // a made-up meal says so: its plan (and so its shortfall) includes the earlier meal's grams
    try {
        const double make_up_g = json::parse(m->plan_json).value("make_up_g", 0.0);
        if (make_up_g > 0) {
            char buf[64];
            std::snprintf(buf, sizeof buf, " (the plan includes %.1f g make-up)", make_up_g);
            why += buf;
        }
    } catch (const std::exception&) {  // an old or empty record: nothing to add
    }
    if (queued && deliver_) {
        queue_outcome(*m, o->status, why, now);
        return;
    }
    store_.set_meal_status(meal_run, o->status, why, now);
    if (o->status == store::MealStatus::kShort)
        raise_event(store_, clock_.now_ms(), store::Severity::kWarning, "meal_short",
                    "meal " + m->pond + " " + m->meal + ": " + why, m->pond, std::nullopt, std::nullopt, out);
    else if (o->status == store::MealStatus::kStopped)
        raise_event(store_, clock_.now_ms(), store::Severity::kWarning, "meal_stopped",
                    "meal " + m->pond + " " + m->meal + ": " + why, m->pond, std::nullopt, std::nullopt, out);
    if (auto mm = store_.get_meal_run(meal_run)) out.push(MealMessage{*mm});
}

// Issue 16: the outcome goes into the writer's queue behind the meal's last results (so it commits with them or
// after); once committed, its event is queued the same way, and each is reported on the core's thread through the
// deliverer after its own commit. A write that fails (the meal ended meanwhile by another path) is logged, not
// reported.
void MealScheduler::queue_outcome(const store::MealRunRecord& m, store::MealStatus status, const std::string& why,
                                  TimeMs now) {
    {
        std::lock_guard<std::mutex> g(finishing_mu_);
        finishing_.insert(m.id);
    }
    const Deliver deliver = deliver_;
    const std::string pond = m.pond, name = m.pond + " " + m.meal;
    store_.set_meal_status_async(
        m.id, status, why, now,
        [this, deliver, status, why, pond, name, now, id = m.id](const store::MealRunRecord* run, bool changed,
                                                                 const std::exception_ptr& error) {
            {
                std::lock_guard<std::mutex> g(finishing_mu_);
                finishing_.erase(id);
            }
            if (error || !run) {
                try {
                    if (error) std::rethrow_exception(error);
                } catch (const std::exception& e) {
                    spdlog::warn("meal run {}: outcome {} not stored: {}", id, store::to_string(status), e.what());
                }
                return;
            }
            const store::MealRunRecord rec = *run;
            deliver([rec](Outbox& out) { out.push(MealMessage{rec}); });
            if (!changed || (status != store::MealStatus::kShort && status != store::MealStatus::kStopped)) return;
            store::NewEvent e;
            e.at_ms = now;
            e.severity = store::Severity::kWarning;
            e.kind = status == store::MealStatus::kShort ? "meal_short" : "meal_stopped";
            e.text = "meal " + name + ": " + why;
            e.pond = pond;
            // on the writer thread: queued into the next batch, never waited for here
            store_.add_event_async(e, [deliver](const store::EventRecord* ev, const std::exception_ptr& err) {
                if (err || !ev) {
                    spdlog::error("meal event not stored");
                    return;
                }
                spdlog::warn("event {}: {}: {}", ev->id, ev->kind, ev->text);
                const store::EventRecord copy = *ev;
                deliver([copy](Outbox& out) { out.push(EventMessage{copy}); });
            });
        });
}

// ---- issue 20: the meals handed to the lines ahead -----------------------------------------------

void MealScheduler::tell_lines(const std::string& meal_key, const char* decision) const {
    if (!claim_sink_) return;
    try {
        claim_sink_(meal_key, decision);
    } catch (const std::exception& e) {  // the line then waits for its grace; the dose ids stay safe
        spdlog::warn("meal {}: claim not published: {}", meal_key, e.what());
    }
}

void MealScheduler::hold_handed_over() {
    Lock run(run_mu_);
    store::MealFilter mf;
    for (auto st : {store::MealStatus::kPending, store::MealStatus::kRunning}) {
        mf.status = st;
        for (const auto& m : store_.list_meal_runs(mf, 200).items)
            if (handover_of(m) && (m.status == store::MealStatus::kPending || m.reason.rfind(kLeftToLine, 0) == 0))
                dispatcher_.hold_back(m.id);
    }
}

std::map<std::string, std::string> MealScheduler::line_holds() const {
    Lock lock(mu_);
    return line_holds_;
}

// Every 2 s real: the meals due within handover_ahead_ms that are not claimed yet are planned
// now, claimed (pending) and their doses created with their ids, held back; then published. The
// lines' holds (the DO gate, a tray rule) are the next plan of each pond as it would be now.
void MealScheduler::hand_over(const FarmEditor::Snapshot& s, TimeMs now, Outbox& out) {
    unpublish_over();
    if (opt_.handover_ahead_ms <= 0) return;
    const std::int64_t st = steady_ms();
    if (started_steady_ms_ < 0) started_steady_ms_ = st;
    // the units report within a second or two of a start: a plan made before would leave them out
    if (st - started_steady_ms_ < 3'000) return;
    if (st - last_handover_steady_ms_ < 2'000) return;
    last_handover_steady_ms_ = st;
    const farm::Farm& farm = *s.farm;
    std::vector<MealTime> meals;
    for (const auto& pond : farm.ponds)
        for (const auto& m : pond.meals) meals.push_back({pond.id, m.id, m.time.minutes});
    std::map<std::string, std::string> holds;
    std::set<std::string> next_seen;
    for (const auto& slot :
         s.calendar->occurrences(meals, now, now + std::max<TimeMs>(opt_.handover_ahead_ms, 86'400'000))) {
        const bool next = next_seen.insert(slot.pond).second;  // occurrences come in time order
        const bool ahead = slot.scheduled_ms <= now + opt_.handover_ahead_ms;
        if (!next && !ahead) continue;
        if (ahead && store_.find_meal_run(slot.pond, slot.meal, slot.local_date)) {
            if (!next) continue;
        }
        // A plan handed to the lines is fixed: the make-up rule's grams go into it when the pond's earlier
        // meal already has its outcome. A meal handed over before that (the point of handing over ahead: the
        // lines feed it if the gateway is gone) carries no make-up; waiting for the earlier outcome instead
        // would leave a gateway gone for two meals with nothing handed over for the second (GatewayDay).
        std::optional<planner::PlannedMeal> plan;
        try {
            auto in = plan_inputs(farm, *s.calendar, slot.pond, now);
            if (ahead && !previous_meal_open(farm, slot))
                if (const farm::Pond* pond = farm.find_pond(slot.pond)) {
                    in.make_up_g = make_up_asked(farm, *pond, slot);
                    if (in.make_up_g > 0)
                        in.delivered_today_g = store_.day_delivered(pond->id, slot.local_date).total_g;
                }
            plan = planner::plan_meal(farm, slot.pond, *farm::parse_date(slot.local_date), slot.meal, in);
        } catch (const std::exception& e) {
            spdlog::warn("meal {} {} {}: not handed over: {}", slot.pond, slot.meal, slot.local_date, e.what());
            continue;
        }
        if (plan->status == planner::MealStatus::kHeld) {
            if (next) holds[slot.pond] = plan->reason.empty() ? "held" : plan->reason;
            continue;  // not handed over: it is decided at its time
        }
        if (!ahead || store_.find_meal_run(slot.pond, slot.meal, slot.local_date)) continue;
        std::size_t planned_doses = 0;
        for (const auto& share : plan->allocation.dispensers) planned_doses += share.doses_g.size();
        if (planned_doses == 0) continue;  // no dispenser to feed it now: tried again, decided at its time
        json rec = planner::to_json(*plan);
        rec["handover"] = {{"at_ms", now},
                           {"grace_ms", opt_.line_grace_ms},
                           {"window_ms", opt_.line_window_ms},
                           {"meal_cap", opt_.meal_cap},
                           {"day_cap", opt_.day_cap}};
        store::NewMealRun nm;
        nm.pond = slot.pond;
        nm.meal = slot.meal;
        nm.local_date = slot.local_date;
        nm.local_time = format_hh_mm(slot.minute_of_day);
        nm.scheduled_at_ms = slot.scheduled_ms;
        nm.planned_g = plan->allocation.total_g;
        nm.plan_json = rec.dump();
        nm.now_ms = now;
        const auto claim = store_.claim_meal_run(nm);
        if (!claim.inserted) continue;
        const auto doses = dispatcher_.create_held_doses(claim.id, plan->allocation.dispensers, farm, slot.pond,
                                                         slot.local_date, now, out);
        spdlog::info("meal {} {} {}: {:.1f} g in {} doses handed to the lines ahead", slot.pond, slot.meal,
                     slot.local_date, nm.planned_g, doses.size());
        if (auto m = store_.get_meal_run(claim.id)) out.push(MealMessage{*m});
    }
    {
        Lock lock(mu_);
        line_holds_ = std::move(holds);
    }
    publish_handed_over(now);
}

// The handed-over meals not published by this run yet (all of them after a restart: the
// transient-local samples went with the old process), each dose on PlannedDose.
void MealScheduler::publish_handed_over(TimeMs now) {
    if (!plan_sink_) return;
    store::MealFilter mf;
    mf.status = store::MealStatus::kPending;
    for (const auto& m : store_.list_meal_runs(mf, 200).items) {
        if (published_.count(m.id)) continue;
        const auto h = handover_of(m);
        if (!h) continue;
        store::DoseFilter f;
        f.meal_run = m.id;
        const auto doses = store_.list_doses(f, 500).items;
        std::map<std::string, int> per_bus;
        for (const auto& d : doses) ++per_bus[d.bus];
        try {
            for (const auto& d : doses) {
                const bus::DoseRequest r = DoseDispatcher::request_of(d);
                bus::PlannedDoseIn p;
                p.unit = r.unit;
                p.dose_id = r.dose_id;
                p.target_mg = r.target_mg;
                p.controller = r.controller;
                p.flags = r.flags;
                p.pond = m.pond;
                p.meal_key = m.pond + "/" + m.meal + "/" + m.local_date;
                p.local_date = m.local_date;
                p.start_ms = m.scheduled_at_ms;
                p.grace_ms = h->value("grace_ms", opt_.line_grace_ms);
                p.window_end_ms = m.scheduled_at_ms + h->value("window_ms", opt_.line_window_ms);
                p.meal_doses = per_bus[d.bus];
                p.meal_cap = h->value("meal_cap", opt_.meal_cap);
                p.day_cap = h->value("day_cap", opt_.day_cap);
                plan_sink_(d.bus, p);
            }
            published_.insert(m.id);
        } catch (const std::exception& e) {  // tried again on the next hand-over tick
            spdlog::warn("meal run {}: hand-over not published: {}", m.id, e.what());
        }
    }
    (void)now;
}

// A handed-over meal at its time. Up to its grace the gateway decides it as any meal, with the
// plan handed over (the doses exist with their ids); past it the meal is the line's: the gateway
// says so (the line then takes it even if it saw the gateway back) and waits for the results.
void MealScheduler::run_handed_meal(const FarmEditor::Snapshot& s, const MealDecision& d,
                                    const store::MealRunRecord& run, const std::string& hold_reason, TimeMs now,
                                    Outbox& out) {
    (void)s;
    const auto h = handover_of(run);
    const TimeMs grace = h ? h->value("grace_ms", opt_.line_grace_ms) : opt_.line_grace_ms;
    const std::string meal_key = run.pond + "/" + run.meal + "/" + run.local_date;
    const std::string name = run.pond + " " + run.meal + " (" + run.local_time + ")";
    if (now > run.scheduled_at_ms + grace) {
        const std::string why = std::string(kLeftToLine) + ": the gateway was not up by its time + " +
                                std::to_string(grace / 60'000) + " min; the line feeds it or ends its doses";
        tell_lines(meal_key, "line");
        store_.set_meal_status(run.id, store::MealStatus::kRunning, why, now);
        raise_event(store_, clock_.now_ms(), store::Severity::kWarning, "meal_left_to_line",
                    "meal " + name + ": " + why, run.pond, std::nullopt, std::nullopt, out);
        finish_locked(run.id, now, out);
        if (auto m = store_.get_meal_run(run.id)) out.push(MealMessage{*m});
        return;
    }
    const PondRuntime rt = runtime(run.pond);
    auto not_fed = [&](store::MealStatus st, const std::string& why, const char* kind, const char* decision) {
        tell_lines(meal_key, decision);
        dispatcher_.withdraw(run.id, "not fed: " + why, out);
        store_.set_meal_status(run.id, st, why, now);
        raise_event(store_, clock_.now_ms(), store::Severity::kWarning, kind, "meal " + name + ": " + why, run.pond,
                    std::nullopt, std::nullopt, out);
        if (auto m = store_.get_meal_run(run.id)) out.push(MealMessage{*m});
    };
    if (rt.paused) {
        ++missed_;
        not_fed(store::MealStatus::kSkipped, "pond paused" + (rt.paused_reason.empty() ? "" : ": " + rt.paused_reason),
                "meal_skipped", "skipped");
        return;
    }
    if (!hold_reason.empty()) {
        ++held_;
        not_fed(store::MealStatus::kHeld, hold_reason, "meal_held", "held");
        return;
    }
    ++fired_;
    tell_lines(meal_key, "fed");
    std::string why = (d.fire ? d.reason : std::string("within its grace")) + "; the plan handed over ahead";
    try {  // a made-up meal says so, as one planned at its time does
        const auto plan = json::parse(run.plan_json);
        if (const auto r = plan.find("make_up_reason"); r != plan.end() && r->is_string())
            why += "; " + r->get<std::string>();
    } catch (const std::exception&) {  // an old or empty record: nothing to add
    }
    store_.set_meal_status(run.id, store::MealStatus::kRunning, why, now);
    spdlog::info("meal {}: {:.1f} g, the plan handed over ahead", name, run.planned_g);
    dispatcher_.release(run.id);
    finish_locked(run.id, now, out);
    if (auto m = store_.get_meal_run(run.id)) out.push(MealMessage{*m});
}

// The planned doses this run published whose meal is over (ended, held, skipped, missed, or gone)
// are unregistered: keep-last 1 per dose id would otherwise keep every dose of the year in the
// writer's transient-local history, replayed to every bridge that joins.
void MealScheduler::unpublish_over() {
    for (auto it = published_.begin(); it != published_.end();) {
        const auto m = store_.get_meal_run(*it);
        if (m && !store::is_final(m->status) && m->status != store::MealStatus::kHeld) {
            ++it;
            continue;
        }
        store::DoseFilter f;
        f.meal_run = *it;
        const auto doses = store_.list_doses(f, 500).items;
        try {
            if (plan_over_sink_)
                for (const auto& d : doses) plan_over_sink_(d.bus, d.unit_id, d.id);
        } catch (const std::exception& e) {  // tried again on the next hand-over tick
            spdlog::warn("meal run {}: planned doses not unregistered: {}", *it, e.what());
            ++it;
            continue;
        }
        it = published_.erase(it);
    }
}

// A meal left to the line stays running until the bridges' results end its doses. If no bridge ever
// reports (its line, its computer or its state folder is gone), it would run forever: past its window
// (+ kLineReportWaitFarmMs) its doses still open end lost (fault no_line_report), and the meal with
// them, short, its reason saying why (finish_locked). Every 10 s real.
void MealScheduler::end_unreported_line_meals(TimeMs now, Outbox& out) {
    const std::int64_t st = steady_ms();
    if (st - started_steady_ms_ < opt_.line_report_wait_real_ms || st - line_watch_steady_ms_ < 10'000) return;
    line_watch_steady_ms_ = st;
    store::MealFilter mf;
    mf.status = store::MealStatus::kRunning;
    for (const auto& m : store_.list_meal_runs(mf, 200).items) {
        if (m.reason.rfind(kLeftToLine, 0) != 0) continue;
        const auto h = handover_of(m);
        if (!h) continue;
        const TimeMs window_end = m.scheduled_at_ms + h->value("window_ms", opt_.line_window_ms);
        if (now <= window_end + kLineReportWaitFarmMs) continue;
        const auto ended = dispatcher_.end_unreported(
            m.id, "left to the line, and no bridge reported on it by the end of the meal's window + 30 min", out);
        if (!ended.empty())
            spdlog::warn("meal {} {} {}: {} doses no bridge reported on, ended lost", m.pond, m.meal, m.local_date,
                         ended.size());
        finish_locked(m.id, now, out);
    }
}

}  // namespace feeder::service
