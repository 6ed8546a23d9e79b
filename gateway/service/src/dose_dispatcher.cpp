// DoseDispatcher: dose creation and sending, re-sends, the no-answer watchdog, progress and results into the store.
#include "feeder/service/dose_dispatcher.hpp"

#include <cmath>
#include <cstdio>
#include <future>
#include <memory>

#include <spdlog/spdlog.h>

#include "feeder/api/service.hpp"
#include "feeder/farm/config.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::service {

namespace p = feeder::proto;

namespace {

std::uint16_t controller_code(farm::Controller c) {
    switch (c) {
        case farm::Controller::kP: return p::controller::kP;
        case farm::Controller::kFuzzy: return p::controller::kFuzzy;
        case farm::Controller::kStr: return p::controller::kStr;
    }
    return p::controller::kFuzzy;
}

// One dose of a meal's plan for one dispenser, as the scheduler asks it (sent now or held for the line).
store::NewDose meal_dose(const farm::Dispenser& disp, const std::string& pond, std::int64_t meal_run, double target_g,
                         const std::string& local_day, TimeMs now) {
    store::NewDose nd;
    nd.pond = pond;
    nd.zone = disp.zone;
    nd.dispenser = disp.id;
    nd.bus = disp.bus;
    nd.unit_id = disp.unit_id;
    nd.meal_run = meal_run;
    nd.target_g = target_g;
    nd.controller = farm::to_string(disp.controller);
    nd.requested_by = "scheduler";
    nd.created_at_ms = now;
    nd.local_day = local_day;
    return nd;
}

}  // namespace

DoseDispatcher::DoseDispatcher(store::Store& store, const FarmClock& clock, Options o)
    : store_(store), clock_(clock), opt_([&o] {
          if (!o.steady_clock_ms) o.steady_clock_ms = [] { return steady_ms(); };
          return o;
      }()) {}

void DoseDispatcher::set_link(DoseLink* link) {
    Lock lock(mu_);
    link_ = link;
}

bool DoseDispatcher::has_link() const {
    Lock lock(mu_);
    return link_ != nullptr;
}

int DoseDispatcher::bridges_matched() const {
    Lock lock(mu_);
    return link_ ? link_->bridges_matched() : 0;
}

namespace {

// The completion of a write that is not waited for: its failure is logged (it runs on the store's writer thread).
store::Store::Done log_failure(const char* what, std::uint32_t dose_id) {
    return [what, dose_id](const std::exception_ptr& error) {
        if (!error) return;
        try {
            std::rethrow_exception(error);
        } catch (const std::exception& e) {
            spdlog::warn("dose {}: {} not stored: {}", dose_id, what, e.what());
        }
    };
}

}  // namespace

bus::DoseRequest DoseDispatcher::request_of(const store::DoseRecord& d) {
    bus::DoseRequest r;
    r.bus = d.bus;
    r.unit = d.unit_id;
    r.dose_id = d.id;
    r.target_mg = static_cast<std::int32_t>(std::lround(d.target_g * 1000.0));
    const auto c = farm::controller_from_string(d.controller);
    r.controller = controller_code(c.value_or(farm::Controller::kFuzzy));
    r.flags = static_cast<std::uint16_t>(1u << 0);  // auto_release: the tray tips the feed into the pond
    return r;
}

void DoseDispatcher::send_locked(const store::DoseRecord& d) {
    if (!link_) throw std::runtime_error("no link to the bridges");
    link_->send(request_of(d));
    store_.mark_sent(d.id, clock_.now_ms());
    auto& w = watch_[d.id];
    w.sent_steady_ms = now_steady();
    w.warned = false;
}

void DoseDispatcher::reconcile() {
    Lock lock(mu_);
    const TimeMs now = clock_.now_ms();
    // Ask again with the same id (the bridge runs an id once and answers again for one that is
    // over); a very old one is only waited for.
    for (const auto& d : store_.unfinished_doses()) {
        if (d.status == store::DoseStatus::kPending && d.meal_run && held_meals_.count(*d.meal_run)) continue;
        const TimeMs age = now - d.created_at_ms;
        if (age <= opt_.resend_max_age_ms || clock_.scale() != 1.0) {
            try {
                send_locked(d);
                ++resent_;
                spdlog::info("dose {} ({}, {:.1f} g): {} before the restart, asked again", d.id, d.dispenser,
                             d.target_g, store::to_string(d.status));
            } catch (const std::exception& e) {
                spdlog::error("dose {}: re-send failed: {}", d.id, e.what());
            }
        } else {
            watch_[d.id] = DoseWatch{now_steady(), false, false};
            spdlog::warn("dose {} ({}): {} and {} min old at start-up: waiting for its result, not re-sent", d.id,
                         d.dispenser, store::to_string(d.status), age / 60'000);
        }
    }
}

store::DoseRecord DoseDispatcher::create_and_send_locked(const store::NewDose& nd, Outbox& out) {
    auto rec = store_.create_dose(nd);  // durable before anything goes out
    try {
        send_locked(rec);
        ++sent_;
        if (auto r = store_.get_dose(rec.id)) rec = *r;
    } catch (const std::exception& e) {
        // stays pending; the tick sends it again
        raise_event(store_, clock_.now_ms(), store::Severity::kWarning, "dose_send_failed",
                    "dose " + std::to_string(rec.id) + " not sent yet: " + e.what(), rec.pond, rec.dispenser, rec.id,
                    out);
    }
    out.push(DoseMessage{rec});
    return rec;
}

store::DoseRecord DoseDispatcher::create_and_send(const store::NewDose& nd, Outbox& out) {
    Lock lock(mu_);
    return create_and_send_locked(nd, out);
}

void DoseDispatcher::send_meal_doses(std::int64_t meal_run, const std::vector<planner::DispenserShare>& shares,
                                     const farm::Farm& farm, const std::string& pond, const std::string& local_day,
                                     TimeMs now, Outbox& out) {
    Lock lock(mu_);
    store::DoseFilter f;
    f.meal_run = meal_run;
    std::map<std::string, std::size_t> have;
    for (const auto& d : store_.list_doses(f, 500).items) ++have[d.dispenser];
    std::vector<store::NewDose> todo;
    for (const auto& share : shares) {
        const farm::Dispenser* disp = farm.find_dispenser(share.dispenser);
        if (!disp) continue;
        for (std::size_t i = have[share.dispenser]; i < share.doses_g.size(); ++i)
            todo.push_back(meal_dose(*disp, pond, meal_run, share.doses_g[i], local_day, now));
    }
    // Issue 16: the meal's doses are created in one batch of the store (one commit), then sent, then marked sent
    // in one more, instead of two commits a dose one after the other (100 ponds' meals at once were 2,000 fsyncs
    // in a row, and the last pond's meal started seconds late). Each is still durable as pending before its
    // command goes out, and marked sent before this returns (the watchdog sends a pending one again).
    std::vector<std::future<store::DoseRecord>> created;
    for (const auto& nd : todo) {
        auto p = std::make_shared<std::promise<store::DoseRecord>>();
        created.push_back(p->get_future());
        store_.create_dose_async(nd, [p](const store::DoseRecord* r, const std::exception_ptr& e) {
            if (e)
                p->set_exception(e);
            else
                p->set_value(*r);
        });
    }
    std::vector<store::DoseRecord> recs;
    std::exception_ptr first_error;
    for (auto& c : created) try {
            recs.push_back(c.get());
        } catch (...) {
            if (!first_error) first_error = std::current_exception();
        }
    std::vector<std::pair<std::size_t, std::future<void>>> marked;
    const TimeMs sent_at = clock_.now_ms();
    for (std::size_t i = 0; i < recs.size(); ++i) {
        auto& rec = recs[i];
        try {
            if (!link_) throw std::runtime_error("no link to the bridges");
            link_->send(request_of(rec));
            auto& w = watch_[rec.id];
            w.sent_steady_ms = now_steady();
            w.warned = false;
            ++sent_;
            auto p = std::make_shared<std::promise<void>>();
            marked.emplace_back(i, p->get_future());
            store_.mark_sent_async(rec.id, sent_at, [p](const std::exception_ptr& e) {
                if (e)
                    p->set_exception(e);
                else
                    p->set_value();
            });
        } catch (const std::exception& e) {
            // stays pending; the tick sends it again
            raise_event(store_, clock_.now_ms(), store::Severity::kWarning, "dose_send_failed",
                        "dose " + std::to_string(rec.id) + " not sent yet: " + e.what(), rec.pond, rec.dispenser,
                        rec.id, out);
        }
    }
    for (auto& [i, m] : marked) try {
            m.get();
            recs[i].status = store::DoseStatus::kSent;
            recs[i].sent_at_ms = sent_at;
        } catch (const std::exception& e) {
            spdlog::warn("dose {}: sent, but not marked sent: {}", recs[i].id, e.what());
        }
    for (const auto& rec : recs) out.push(DoseMessage{rec});
    if (first_error) std::rethrow_exception(first_error);
}

std::vector<store::DoseRecord> DoseDispatcher::create_held_doses(std::int64_t meal_run,
                                                                 const std::vector<planner::DispenserShare>& shares,
                                                                 const farm::Farm& farm, const std::string& pond,
                                                                 const std::string& local_day, TimeMs now,
                                                                 Outbox& out) {
    Lock lock(mu_);
    held_meals_.insert(meal_run);  // before the first is created: the watchdog must not send it
    // All of the meal's doses in one batch (one commit), as send_meal_doses does: the hand-over of 100 ponds' next
    // meals was one fsync a dose in a row on the core thread's tick. Each is durable before this returns.
    std::vector<std::future<store::DoseRecord>> created;
    for (const auto& share : shares) {
        const farm::Dispenser* disp = farm.find_dispenser(share.dispenser);
        if (!disp) continue;
        for (double g : share.doses_g) {
            auto p = std::make_shared<std::promise<store::DoseRecord>>();
            created.push_back(p->get_future());
            store_.create_dose_async(meal_dose(*disp, pond, meal_run, g, local_day, now),
                                     [p](const store::DoseRecord* r, const std::exception_ptr& e) {
                                         if (e)
                                             p->set_exception(e);
                                         else
                                             p->set_value(*r);
                                     });
        }
    }
    std::vector<store::DoseRecord> made;
    std::exception_ptr first_error;
    for (auto& c : created) {
        try {
            made.push_back(c.get());
            out.push(DoseMessage{made.back()});
        } catch (...) {
            if (!first_error) first_error = std::current_exception();
        }
    }
    if (first_error) std::rethrow_exception(first_error);  // as before: the caller hears the first failure
    return made;
}

void DoseDispatcher::hold_back(std::int64_t meal_run) {
    Lock lock(mu_);
    held_meals_.insert(meal_run);
}

void DoseDispatcher::release(std::int64_t meal_run) {
    Lock lock(mu_);
    held_meals_.erase(meal_run);
    store::DoseFilter f;
    f.meal_run = meal_run;
    // Sent one by one, marked sent in one batch (one commit for the meal, not one a dose) before this returns.
    std::vector<std::pair<std::uint32_t, std::future<void>>> marked;
    const TimeMs sent_at = clock_.now_ms();
    for (const auto& d : store_.list_doses(f, 500).items) {
        if (d.status != store::DoseStatus::kPending) continue;
        try {
            if (!link_) throw std::runtime_error("no link to the bridges");
            link_->send(request_of(d));
            auto& w = watch_[d.id];
            w.sent_steady_ms = now_steady();
            w.warned = false;
            ++sent_;
            auto p = std::make_shared<std::promise<void>>();
            marked.emplace_back(d.id, p->get_future());
            store_.mark_sent_async(d.id, sent_at, [p](const std::exception_ptr& e) {
                if (e)
                    p->set_exception(e);
                else
                    p->set_value();
            });
        } catch (const std::exception& e) {  // stays pending: the watchdog sends it again
            spdlog::warn("dose {}: not sent yet: {}", d.id, e.what());
        }
    }
    for (auto& [id, m] : marked) {
        try {
            m.get();
        } catch (const std::exception& e) {
            spdlog::warn("dose {}: sent, but not marked sent: {}", id, e.what());
        }
    }
}

std::vector<DoseDispatcher::Completed> DoseDispatcher::end_meal_doses_locked(
    std::int64_t meal_run, Outbox& out,
    const std::function<std::optional<store::DoseResult>(const store::DoseRecord&)>& result_for) {
    std::vector<std::pair<store::DoseRecord, store::DoseResult>> ends;
    store::DoseFilter f;
    f.meal_run = meal_run;
    for (const auto& d : store_.list_doses(f, 500).items)
        if (auto r = result_for(d)) ends.emplace_back(d, std::move(*r));
    return complete_all_locked(ends, out);
}

std::vector<DoseDispatcher::Completed> DoseDispatcher::withdraw(std::int64_t meal_run, const std::string& reason,
                                                                Outbox& out) {
    Lock lock(mu_);
    auto ended =
        end_meal_doses_locked(meal_run, out, [&](const store::DoseRecord& d) -> std::optional<store::DoseResult> {
            if (d.status != store::DoseStatus::kPending) return std::nullopt;
            store::DoseResult r;
            r.status = store::DoseStatus::kFailed;
            r.fault = "not_fed";
            r.reason = reason;
            r.delivered_g = 0.0;
            r.finished_at_ms = clock_.now_ms();
            return r;
        });
    held_meals_.erase(meal_run);
    return ended;
}

std::vector<DoseDispatcher::Completed> DoseDispatcher::end_unreported(std::int64_t meal_run, const std::string& reason,
                                                                      Outbox& out) {
    Lock lock(mu_);
    return end_meal_doses_locked(meal_run, out, [&](const store::DoseRecord& d) -> std::optional<store::DoseResult> {
        if (store::is_final(d.status)) return std::nullopt;
        store::DoseResult r;
        r.status = store::DoseStatus::kLost;
        r.fault = "no_line_report";
        r.reason = reason + " (is feeder-bridge@" + d.bus + " running, on its state folder?)";
        r.delivered_g = d.delivered_g;  // what a progress report said so far, if any
        r.finished_at_ms = clock_.now_ms();
        return r;
    });
}

std::optional<store::DoseRecord> DoseDispatcher::prior_request(const std::string& request_id,
                                                               const store::NewDose& d) const {
    auto prior = store_.find_by_request_id(request_id);
    if (!prior) return std::nullopt;
    if (prior->dispenser != d.dispenser || std::fabs(prior->target_g - d.target_g) > 1e-6 ||
        prior->controller != d.controller)
        throw api::ApiError::conflict("request_id '" + request_id + "' was used for dose " + std::to_string(prior->id) +
                                      " with other parameters");
    return prior;
}

store::DoseRecord DoseDispatcher::create_manual(const store::NewDose& nd, Outbox& out) {
    Lock lock(mu_);  // the busy check and the creation are one step
    for (const auto& x : store_.unfinished_doses())
        if (x.dispenser == nd.dispenser)
            throw api::ApiError::conflict("dispenser '" + nd.dispenser + "' is busy with dose " + std::to_string(x.id) +
                                          " (" + store::to_string(x.status) + ")");
    return create_and_send_locked(nd, out);
}

bool DoseDispatcher::stop_all(const std::string& reason, std::string& error) {
    Lock lock(mu_);
    if (!link_) return false;
    try {
        link_->stop_all("", reason);
        return true;
    } catch (const std::exception& e) {
        error = e.what();
        return false;
    }
}

std::vector<DoseDispatcher::Completed> DoseDispatcher::watch(Outbox& out) {
    Lock lock(mu_);
    std::vector<std::pair<store::DoseRecord, store::DoseResult>> lost;
    const std::int64_t now_steady = this->now_steady();
    for (const auto& d : store_.unfinished_doses()) {
        auto it = watch_.find(d.id);
        if (d.status == store::DoseStatus::kPending && d.meal_run && held_meals_.count(*d.meal_run)) continue;
        if (d.status == store::DoseStatus::kPending) {
            // never went out (the link failed): try again every few seconds
            if (it == watch_.end() || now_steady - it->second.sent_steady_ms > 5'000) {
                try {
                    send_locked(d);
                    ++sent_;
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
        if (!w.heard && !w.warned && now_steady - w.sent_steady_ms > opt_.answer_timeout_ms) {
            w.warned = true;
            raise_event(store_, clock_.now_ms(), store::Severity::kAlarm, "dose_no_answer",
                        "dose " + std::to_string(d.id) + " on " + d.dispenser + ": no word from bridge '" + d.bus +
                            "' for " + std::to_string(opt_.answer_timeout_ms / 1000) + " s (is feeder-bridge@" + d.bus +
                            " running and the unit on the line?)",
                        d.pond, d.dispenser, d.id, out);
        }
        if (!w.heard && d.status == store::DoseStatus::kSent && now_steady - w.sent_steady_ms > opt_.lost_after_ms) {
            store::DoseResult r;
            r.status = store::DoseStatus::kLost;
            r.fault = "not_taken";
            r.reason = "no bridge took the command within its 60 s lifespan (is feeder-bridge@" + d.bus +
                       " running, and does it serve unit " + std::to_string(d.unit_id) +
                       "?); if a bridge ran it after all, its result replaces this";
            r.finished_at_ms = clock_.now_ms();
            lost.emplace_back(d, std::move(r));
        }
    }
    return complete_all_locked(lost, out);  // one batch for all of this tick's
}

std::optional<DoseProgressMessage> DoseDispatcher::on_progress(const bus::DoseProgressMsg& m) {
    Lock lock(mu_);
    auto rec = store_.get_dose(m.dose_id);
    if (!rec || rec->bus != m.bus || rec->unit_id != m.unit) return std::nullopt;  // not one of ours
    auto& w = watch_[m.dose_id];
    w.heard = true;
    if (store::is_final(rec->status)) return std::nullopt;
    // status none: the bridge's "held" (queued or sent, not yet running on the unit): heard, not running
    if (m.status == p::dose_status::kNone) return std::nullopt;
    // mark running once, keep the mass so far every 2 s (the result has the final figure; this is for a
    // meal's "delivered so far" and a crash's record). Both are queued for the store's next batch and not
    // waited for: waiting for their commit under mu_ held every report and request behind an fsync (issue 16).
    if (!w.running_marked) {
        store_.mark_running_async(m.dose_id, clock_.now_ms(), log_failure("mark_running", m.dose_id));
        w.running_marked = true;
    }
    const std::int64_t st = now_steady();
    if (st - w.progress_saved_steady_ms >= 2'000) {
        store_.update_progress_async(m.dose_id, m.delivered_mg / 1000.0, log_failure("update_progress", m.dose_id));
        w.progress_saved_steady_ms = st;
    }
    const char* state_name = p::dose_state::name(m.dose_state);
    DoseProgressMessage msg;
    msg.dose_id = m.dose_id;
    msg.dispenser = rec->dispenser;
    msg.pond = rec->pond;
    msg.zone = rec->zone;
    msg.target_g = rec->target_g;
    msg.delivered_g = m.delivered_mg / 1000.0;
    msg.progress_pct = m.progress;
    msg.dose_state = state_name ? state_name : "?";
    msg.elapsed_s = m.elapsed_ds / 10.0;
    msg.at_ms = clock_.now_ms();
    return msg;
}

std::optional<DoseDispatcher::Completed> DoseDispatcher::on_result(const bus::DoseResultMsg& m, Outbox& out) {
    Lock lock(mu_);
    auto rec = store_.get_dose(m.dose_id);
    if (!rec || rec->bus != m.bus || rec->unit_id != m.unit) {
        spdlog::debug("result of dose {} on {} unit {}: not one of ours", m.dose_id, m.bus, m.unit);
        return std::nullopt;
    }
    watch_[m.dose_id].heard = true;
    // the line started it from the plan handed over ahead: recorded as such (issue 20)
    // Queued before the result, so committed with it or before it (the writer keeps the order of its queue).
    if (m.started_by_line && rec->started_by != "line") {
        store_.set_started_by_line_async(m.dose_id, log_failure("started_by line", m.dose_id));
        rec->started_by = "line";
    }
    store::DoseResult r;
    switch (m.status) {
        case p::dose_status::kDelivered: r.status = store::DoseStatus::kDelivered; break;
        case p::dose_status::kAborted: r.status = store::DoseStatus::kAborted; break;
        default: r.status = store::DoseStatus::kFailed; break;
    }
    // a bridge-side end (rejected, cancelled, unknown) has no journal entry and measured nothing
    if (m.journal_sequence != 0 || m.delivered_mg != 0)
        r.delivered_g = m.delivered_mg / 1000.0;
    else
        r.delivered_g = 0.0;
    const char* fault = m.fault ? p::fault_code::name(m.fault) : nullptr;
    r.fault = fault ? fault : (m.fault ? "fault" + std::to_string(m.fault) : "");
    r.reason = m.reason;
    const char* outcome = bus::dose_outcome::name(m.outcome);
    if (m.outcome == bus::dose_outcome::kUnknown) {
        // the unit may have run it, and nothing can tell any more: nothing is claimed as fed
        r.status = store::DoseStatus::kLost;
        r.delivered_g = std::nullopt;
        r.fault = "unknown";
    } else if (m.journal_sequence == 0 && r.status == store::DoseStatus::kFailed && r.fault.empty()) {
        // rejected (or, from a bridge older than the outcome field, not stated)
        r.fault = m.outcome != bus::dose_outcome::kNone && outcome ? outcome : "refused_by_bridge";
    }
    r.finished_at_ms = clock_.now_ms();
    bool waits = false;
    {
        std::lock_guard<std::mutex> g(done_mu_);
        waits = !wake_;
    }
    if (waits) return ended_locked(store_.complete_dose(rec->id, r), r, out, false);
    // Queued behind this dose's earlier writes (its running mark, its progress): the writer commits its queue in
    // order, so the result is never overtaken by them, and a late progress finds the dose final and changes nothing.
    store_.complete_dose_async(
        rec->id, r, [this, r, id = rec->id](const store::Completion* c, const std::exception_ptr& e) {
            if (e) {
                // Not stored, so not reported: the dose stays as it was (the bridge's next repeat of the result, a
                // restart's reconcile or the watchdog ends it), never shown final without a record.
                log_failure("result", id)(e);
                return;
            }
            committed(Committed{*c, r}, nullptr);
        });
    return std::nullopt;
}

void DoseDispatcher::set_wake(std::function<void()> wake) {
    std::lock_guard<std::mutex> g(done_mu_);
    wake_ = std::move(wake);
}

void DoseDispatcher::committed(Committed c, store::EventRecord* e) {
    std::function<void()> wake;
    {
        std::lock_guard<std::mutex> g(done_mu_);
        if (e)
            committed_events_.push_back(*e);
        else
            committed_.push_back(std::move(c));
        // One wake for everything that commits until take_results runs: a batch of 500 results is one post.
        if (!wake_pending_ && wake_) {
            wake_pending_ = true;
            wake = wake_;
        }
    }
    if (wake) wake();
}

std::vector<DoseDispatcher::Completed> DoseDispatcher::take_results(Outbox& out) {
    std::vector<Committed> got;
    std::vector<store::EventRecord> events;
    bool async = false;
    {
        std::lock_guard<std::mutex> g(done_mu_);
        got.swap(committed_);
        events.swap(committed_events_);
        wake_pending_ = false;
        async = static_cast<bool>(wake_);
    }
    for (const auto& e : events) {
        spdlog::error("event {}: {}: {}", e.id, e.kind, e.text);
        out.push(EventMessage{e});
    }
    Lock lock(mu_);
    std::vector<Completed> ended;
    for (const auto& x : got)
        if (auto c = ended_locked(x.completion, x.result, out, async)) ended.push_back(std::move(*c));
    return ended;
}

std::vector<DoseDispatcher::Completed> DoseDispatcher::complete_all_locked(
    const std::vector<std::pair<store::DoseRecord, store::DoseResult>>& ends, Outbox& out) {
    std::vector<std::future<store::Completion>> pending;
    pending.reserve(ends.size());
    for (const auto& [rec, r] : ends) {
        auto p = std::make_shared<std::promise<store::Completion>>();
        pending.push_back(p->get_future());
        store_.complete_dose_async(rec.id, r, [p](const store::Completion* c, const std::exception_ptr& e) {
            if (e)
                p->set_exception(e);
            else
                p->set_value(*c);
        });
    }
    std::vector<Completed> ended;
    for (std::size_t i = 0; i < pending.size(); ++i) {
        try {
            if (auto c = ended_locked(pending[i].get(), ends[i].second, out, false)) ended.push_back(std::move(*c));
        } catch (const std::exception& e) {
            // That one stays unfinished (the next watch or meal end tries again); the others are still reported.
            spdlog::warn("dose {}: {} not stored: {}", ends[i].first.id, store::to_string(ends[i].second.status),
                         e.what());
        }
    }
    return ended;
}

std::optional<DoseDispatcher::Completed> DoseDispatcher::ended_locked(const store::Completion& c,
                                                                      const store::DoseResult& r, Outbox& out,
                                                                      bool alarm_async) {
    const store::DoseRecord& rec = c.dose;
    watch_.erase(rec.id);
    if (!c.changed()) return std::nullopt;
    ++final_;
    if (r.status != store::DoseStatus::kDelivered) {
        char buf[200];
        std::snprintf(buf, sizeof buf, "dose %u on %s %s: %.1f g of %.1f g (%s)", rec.id, rec.dispenser.c_str(),
                      store::to_string(r.status), r.delivered_g.value_or(0), rec.target_g,
                      r.fault.empty() ? "no fault code" : r.fault.c_str());
        std::string text = buf;
        if (!r.reason.empty()) text += ": " + r.reason;
        const std::string kind = "dose_" + std::string(store::to_string(r.status));
        if (alarm_async) {
            // A stop-all aborts every running dose: 500 alarms, which must not be 500 fsyncs on the core's thread
            // either. Queued; its EventMessage goes out with a later take_results, once committed.
            store::NewEvent e;
            e.at_ms = clock_.now_ms();
            e.severity = store::Severity::kAlarm;
            e.kind = kind;
            e.text = text;
            e.pond = rec.pond;
            e.dispenser = rec.dispenser;
            e.dose = rec.id;
            store_.add_event_async(e, [this, id = rec.id](const store::EventRecord* ev, const std::exception_ptr& err) {
                if (err) {
                    log_failure("alarm", id)(err);
                    return;
                }
                store::EventRecord copy = *ev;
                committed(Committed{}, &copy);
            });
        } else {
            raise_event(store_, clock_.now_ms(), store::Severity::kAlarm, kind, text, rec.pond, rec.dispenser, rec.id,
                        out);
        }
    }
    return Completed{c.dose, r.status, r.delivered_g};
}

}  // namespace feeder::service
