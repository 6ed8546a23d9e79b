// GatewayCore: the components' construction, start-up, the tick and the bridges' reports routed between them.
#include "feeder/service/core.hpp"

#include <algorithm>
#include <set>

#include <spdlog/spdlog.h>

#include "feeder/service/views.hpp"

namespace feeder::service {

using api::json;

namespace {

std::unique_ptr<store::Store> open_store(const CoreOptions& o) {
    std::filesystem::create_directories(o.data_dir);
    store::StoreOptions so;
    so.audit_retention_days = o.audit_retention_days;
    so.first_dose_id = std::max<std::int64_t>(1, system_ms() / 1000 - 1'735'689'600);  // s since 2025-01-01
    return store::Store::open((o.data_dir / "gateway.db").string(), so);
}

}  // namespace

GatewayCore::GatewayCore(CoreOptions options)
    : options_(std::move(options)),
      store_(open_store(options_)),
      editor_(std::make_unique<FarmEditor>(*store_, options_.clock, options_.config_path, options_.reset_farm)),
      units_(*store_, options_.clock),
      dispatcher_(*store_, options_.clock,
                  [this] {
                      DoseDispatcher::Options o;
                      o.answer_timeout_ms = options_.dose_answer_timeout_ms;
                      o.resend_max_age_ms = options_.resend_max_age_ms;
                      return o;
                  }()),
      scheduler_(std::make_unique<MealScheduler>(
          *store_, options_.clock, *editor_, units_, dispatcher_,
          MealScheduler::Options{options_.resend_max_age_ms, options_.first_start_lookback_ms,
                                 options_.handover_ahead_ms, options_.line_grace_ms, options_.line_window_ms,
                                 options_.meal_cap, options_.day_cap, options_.line_report_wait_real_ms})) {
    CommissioningHooks h;
    h.registers = [this](const std::string& bus, int unit) -> std::unique_ptr<commission::Registers> {
        bus::RegisterPort* port = link_ != nullptr ? link_->registers() : nullptr;
        if (port == nullptr) throw commission::LinkError("no register tunnel to the bridges");
        return tunnel_registers(*port, bus, unit);
    };
    h.dose = [this](const std::string& dispenser, double target_g, ControllerKind k, double timeout_s,
                    const std::function<void()>& meanwhile, const std::string& by) {
        return commissioning_dose(dispenser, target_g, k, timeout_s, meanwhile, by);
    };
    h.event = [this](const std::string& dispenser, bool warning, const std::string& text) {
        Outbox out;
        raise_event(*store_, options_.clock.now_ms(), warning ? store::Severity::kWarning : store::Severity::kInfo,
                    "commissioning", text, std::nullopt,
                    dispenser.empty() ? std::nullopt : std::optional<std::string>(dispenser), std::nullopt, out);
        emit(out);
    };
    WebhookOptions wo;
    wo.max_attempts = options_.webhook_max_attempts;
    wo.first_retry_ms = options_.webhook_first_retry_ms;
    wo.timeout_ms = options_.webhook_timeout_ms;
    wo.farm_name = editor_->farm()->name;
    webhooks_ = std::make_unique<WebhookSender>(*store_, wo, options_.webhook_post);
    seed_webhooks();
    commissioning_ = std::make_unique<Commissioning>(*store_, options_.clock, std::move(h));
    RolloutHooks fh;
    fh.port = [this]() -> bus::RegisterPort* { return link_ != nullptr ? link_->registers() : nullptr; };
    fh.farm = [this] { return editor_->farm(); };
    fh.meal_conflict = [this](const std::string& pond, std::int64_t window_ms) {
        return meal_conflict(pond, window_ms);
    };
    fh.audit = [this](const std::string& path, const std::string& summary) {
        audit(api::Principal{"gateway", api::Role::kAdmin}, "JOB", path, 200, summary, "");
    };
    fh.event = [this](const std::string& text, bool warning) {
        Outbox out;
        raise_event(*store_, options_.clock.now_ms(), warning ? store::Severity::kWarning : store::Severity::kInfo,
                    "firmware", text, std::nullopt, std::nullopt, std::nullopt, out);
        emit(out);
    };
    firmware_ = std::make_unique<FirmwareRollouts>(*store_, options_.clock, std::move(fh), options_.rollout);
    scheduler_->set_out_of_service(
        [this](const std::string& d) { return commissioning_->busy(d) || firmware_->updating(d); });
}

// The commissioning jobs first: their threads dose and read the units through the others; then the
// webhook sender's thread (what it had not delivered stays queued in the store for the next run). Then every write
// still queued is committed while the dispatcher its callbacks refer to is alive; results committed after the core's
// thread ended are stored, and not reported to a stream that may be gone (a restart's reconcile reads them back).
GatewayCore::~GatewayCore() {
    firmware_.reset();  // a unit in the middle stays "updating" in the store: the next run resumes it
    commissioning_.reset();
    webhooks_->stop();
    dispatcher_.set_wake({});
    store_->flush();
    Outbox dropped;
    dispatcher_.take_results(dropped);
}

void GatewayCore::emit(Outbox& out) {
    for (const auto& m : out.messages())
        if (const auto* e = std::get_if<EventMessage>(&m)) webhooks_->offer(e->event, e->change);
    stream_.emit(out);
}

void GatewayCore::set_executor(Post post) {
    if (post) {
        // a meal's outcome, reported after its commit, on the core's thread like the results
        scheduler_->set_deliver([this, post](std::function<void(Outbox&)> f) {
            post([this, f = std::move(f)] {
                Outbox out;
                try {
                    f(out);
                } catch (const std::exception& e) {
                    spdlog::error("meal outcome: {}", e.what());
                }
                emit(out);
            });
        });
        dispatcher_.set_wake([this, post = std::move(post)] { post([this] { take_results(); }); });
        return;
    }
    scheduler_->set_deliver({});
    dispatcher_.set_wake({});
    store_->flush();  // every result queued so far is committed (or failed) and handed over below
    take_results();
}

void GatewayCore::take_results() {
    Outbox out;
    std::set<std::int64_t> meals;
    try {
        for (const auto& c : dispatcher_.take_results(out)) {
            dose_ended(c, out, false);
            if (c.dose.meal_run) meals.insert(*c.dose.meal_run);
        }
        // A meal of 20 doses ending in one batch is one look at its outcome, not 20.
        for (const std::int64_t m : meals) scheduler_->finish_meal_if_done(m, out);
    } catch (const std::exception& e) {
        spdlog::error("dose results: {}", e.what());
    }
    emit(out);
}

void GatewayCore::set_link(DoseLink* link) {
    link_ = link;
    dispatcher_.set_link(link);
    scheduler_->set_claim_sink([link](const std::string& key, const std::string& decision) {
        if (link != nullptr) link->meal_claim(key, decision);
    });
    scheduler_->set_plan_sink([link](const std::string& bus, const bus::PlannedDoseIn& d) {
        if (link != nullptr) link->planned_dose(bus, d);
    });
    scheduler_->set_plan_over_sink([link](const std::string& bus, int unit, std::uint32_t dose_id) {
        if (link != nullptr) link->planned_dose_over(bus, unit, dose_id);
    });
}

// Issue 20: the heartbeat (4 a second, real time: the lines count the gateway absent after a
// meal's grace in real time) and each pond's hold when it changes, re-sent every 10 s so that a
// lost write is repaired. A pause (an operator's or stop-all's) is a hold the lines obey.
void GatewayCore::tell_lines() {
    if (link_ == nullptr) return;
    const std::int64_t now = steady_ms();
    if (now - last_beat_steady_ms_ < 250) return;
    last_beat_steady_ms_ = now;
    try {
        link_->heartbeat(options_.clock.now_ms(), options_.clock.scale());
        const bool refresh = now - last_holds_steady_ms_ >= 10'000;
        if (refresh) last_holds_steady_ms_ = now;
        const auto plan_holds = scheduler_->line_holds();
        const auto farm = editor_->farm();  // held: a range over a temporary's member would dangle
        for (const auto& p : farm->ponds) {
            const PondRuntime rt = scheduler_->runtime(p.id);
            const auto ph = plan_holds.find(p.id);
            const bool held = rt.paused || ph != plan_holds.end();
            const std::string why = rt.paused ? "pond paused: " + rt.paused_reason
                                    : held    ? "plan held: " + ph->second
                                              : std::string();
            auto& told = holds_told_[p.id];
            if (!refresh && told.has_value() && told->first == held && told->second == why) continue;
            link_->feeding_hold(p.id, held, why);
            told = std::make_pair(held, why);
        }
    } catch (const std::exception& e) {
        spdlog::warn("heartbeat to the lines: {}", e.what());
    }
}

void GatewayCore::set_stream(StreamFn fn) { stream_.set(std::move(fn)); }

void GatewayCore::start() {
    Outbox out;
    // doses an earlier run left unfinished first, then the meals they belong to; the doses of
    // meals handed to the lines ahead and not released are not the gateway's to send
    scheduler_->hold_handed_over();
    dispatcher_.reconcile();
    commissioning_->start();  // jobs a killed gateway left: ended, their units made safe
    firmware_->start();       // a roll-out a killed gateway left: resumed (the unit kept its progress)
    scheduler_->start(out);
    webhooks_->start();  // what an earlier run left queued goes first
    raise_event(*store_, options_.clock.now_ms(), store::Severity::kInfo, "gateway_started",
                "gateway started (farm " + editor_->farm()->name + ")", std::nullopt, std::nullopt, std::nullopt, out);
    emit(out);
}

void GatewayCore::tick() {
    Outbox out;
    tell_lines();
    resume_due(out);  // before the tick: a meal due at the end of a timed pause is fed
    scheduler_->tick(out);
    if (scheduler_->started()) {
        try {
            // the dispatcher's watchdog: re-sends, alarms, and doses that end lost by its rule
            for (const auto& c : dispatcher_.watch(out)) dose_ended(c, out);
        } catch (const std::exception& e) {
            spdlog::error("dose watchdog: {}", e.what());
        }
    }
    emit(out);
}

// A dose reached its final status: the unit's state, the stream, and its meal when that was the last.
void GatewayCore::dose_ended(const DoseDispatcher::Completed& c, Outbox& out, bool finish_meal) {
    const auto farm = editor_->farm();
    units_.note_result(farm->find_dispenser(c.dose.dispenser), c.dose.dispenser, c.dose.id, store::to_string(c.status),
                       c.delivered_g, c.dose.target_g, out);
    out.push(DoseMessage{c.dose});
    if (finish_meal && c.dose.meal_run) scheduler_->finish_meal_if_done(*c.dose.meal_run, out);
}

// ---- views ----------------------------------------------------------------------------------------

json GatewayCore::dispenser_view(const farm::Dispenser& d) const {
    const UnitView u = units_.view(d.id);
    return dispenser_json(d, &u);
}

json GatewayCore::zone_view(const farm::Farm& farm, const farm::Pond& p, const farm::Zone& z) const {
    const auto est = editor_->estimator(p.id);
    return zone_json(farm, p, z, est ? &*est : nullptr, options_.clock.now_ms());
}

json GatewayCore::pond_view(const farm::Farm& farm, const farm::Pond& p) const {
    const auto est = editor_->estimator(p.id);
    return pond_json(farm, p, scheduler_->runtime(p.id), est ? &*est : nullptr, *store_, options_.clock.now_ms());
}

// ---- the bridges' reports ------------------------------------------------------------------------

void GatewayCore::on_unit_identity(const bus::UnitIdentityMsg& m) {
    Outbox out;
    units_.on_identity(*editor_->farm(), m, out);
    emit(out);
}

void GatewayCore::on_unit_state(const bus::UnitStateMsg& m) {
    Outbox out;
    units_.on_state(*editor_->farm(), m, out);
    emit(out);
}

void GatewayCore::on_dose_progress(const bus::DoseProgressMsg& m) {
    units_.count_report();
    auto p = dispatcher_.on_progress(m);
    if (!p) return;
    units_.note_progress(p->dispenser, p->dose_id, p->progress_pct);
    Outbox out;
    out.push(std::move(*p));
    emit(out);
}

void GatewayCore::on_dose_result(const bus::DoseResultMsg& m) {
    units_.count_report();
    Outbox out;
    // With the core's executor set the result is only queued here (nullopt); take_results reports it once committed.
    if (auto c = dispatcher_.on_result(m, out)) dose_ended(*c, out);
    emit(out);
}

void GatewayCore::on_bus_health(const bus::BusHealthMsg& m) { units_.on_bus_health(m); }

void GatewayCore::on_event(const bus::BridgeEvent&) {}

}  // namespace feeder::service
