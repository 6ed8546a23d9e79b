// Commissioning jobs: the procedure on a thread per job, its prompts answered over the API, every change kept in the store.
#include "feeder/service/commissioning.hpp"

#include <chrono>

#include <spdlog/spdlog.h>

#include "feeder/api/service.hpp"
#include "feeder/service/meal_calendar.hpp"

namespace feeder::service {

using api::ApiError;
using nlohmann::json;

namespace {

const char* kNextIdKey = "commissioning/next_id";
std::string job_key(std::int64_t id) { return "commissioning/job/" + std::to_string(id); }

bool finished(const std::string& state) {
    return state == "done" || state == "failed" || state == "aborted" || state == "rolled_back";
}

json image_json(const std::vector<uint16_t>& img) { return img; }
std::vector<uint16_t> image_from(const json& j) {
    std::vector<uint16_t> out;
    if (j.is_array())
        for (const auto& w : j) out.push_back(w.get<uint16_t>());
    return out;
}

class TunnelRegisters final : public commission::Registers {
public:
    TunnelRegisters(bus::RegisterPort& port, std::string bus, int unit, std::chrono::milliseconds timeout)
        : port_(port), bus_(std::move(bus)), unit_(unit), timeout_(timeout) {}
    void read(uint8_t fc, uint16_t address, uint16_t count, uint16_t* out) override {
        const bus::RegisterReply r = call(bus::make_register_request(bus_, unit_, fc, address, count));
        if (r.count < count) throw commission::LinkError("short reply from unit " + std::to_string(unit_));
        for (uint16_t i = 0; i < count; ++i) out[i] = r.words[i];
    }
    void write(uint16_t address, uint16_t count, const uint16_t* words) override {
        call(bus::make_register_request(bus_, unit_, bus::kFcWriteMultiple, address, count,
                                        std::vector<uint16_t>(words, words + count)));
    }

private:
    bus::RegisterReply call(const bus::RegisterRequest& req) {
        bus::RegisterReply r;
        for (int attempt = 0; attempt < 2; ++attempt) {
            r = port_.call(req, timeout_);
            if (bus::ok(r)) return r;
            if (r.status != bus::register_status::kTimeout) break;
        }
        throw commission::LinkError("unit " + std::to_string(unit_) + " on " + bus_ + ": " + bus::describe(r));
    }
    bus::RegisterPort& port_;
    std::string bus_;
    int unit_;
    std::chrono::milliseconds timeout_;
};

}  // namespace

std::unique_ptr<commission::Registers> tunnel_registers(bus::RegisterPort& port, std::string bus, int unit,
                                                        std::chrono::milliseconds timeout) {
    return std::make_unique<TunnelRegisters>(port, std::move(bus), unit, timeout);
}

bool wait_until_released(commission::UnitLink& link, const std::function<void()>& meanwhile, double max_s) {
    constexpr double kPollS = 0.2;
    for (double waited = 0;; waited += kPollS) {
        const commission::LiveView v = link.live();
        if (!v.online || v.mode != "dosing") return true;  // an offline unit is the next step's to report
        if (waited >= max_s) return false;
        if (meanwhile) meanwhile();
        link.wait_s(kPollS);
    }
}

// One job's live part: its state as stored, what the operator was asked, and the answer.
struct Commissioning::Job {
    json doc;                 // the stored job (under Commissioning::mu_)
    std::string waiting_for;  // "", "place", "fill_hopper", "review"
    std::string answer;       // the action that answers it
    std::atomic<bool> cancel{false};
    std::condition_variable cv;
};

// The procedure's person, played through the job's prompts.
class Commissioning::JobOperator final : public commission::Operator {
public:
    JobOperator(Commissioning& c, std::shared_ptr<Job> j) : c_(c), j_(std::move(j)) {}

    void place(double mass_g, const std::string& prompt, const std::function<void()>& meanwhile) override {
        ask("place", {{"kind", "place"}, {"mass_g", mass_g}, {"text", prompt}}, meanwhile, {"next"});
    }
    void fill_hopper(const std::string& prompt, const std::function<void()>& meanwhile) override {
        ask("fill_hopper", {{"kind", "fill_hopper"}, {"text", prompt}}, meanwhile, {"next"});
    }
    commission::Verdict review(const std::string& step, const json& figures) override {
        const std::string a = ask("review",
                                  {{"kind", "review"},
                                   {"step", step},
                                   {"figures", figures},
                                   {"text", "Review the " + step + " fit: accept, redo or abort"}},
                                  nullptr, {"accept", "redo"});
        return a == "accept" ? commission::Verdict::kAccept : commission::Verdict::kRedo;
    }
    void progress(const std::string& step, double fraction, const std::string& text) override {
        json copy;
        {
            std::lock_guard<std::mutex> lock(c_.mu_);
            json& d = j_->doc;
            const bool step_changed = d.value("step", "") != step;
            d["step"] = step;
            d["progress"] = {{"fraction", std::round(fraction * 1000) / 1000}, {"text", text}};
            if (!step_changed && ++n_ % 10 != 0) return;  // the store sees every step, and every tenth update
            copy = d;
        }
        c_.save(copy);
    }
    void checkpoint(const commission::CommissionRecord& r) {
        json copy;
        {
            std::lock_guard<std::mutex> lock(c_.mu_);
            json& d = j_->doc;
            d["previous_generation"] = r.previous_generation;
            d["previous_image"] = image_json(r.previous_image);
            d["was_blank"] = r.was_blank;
            d["changed"] = !r.final_image.empty();
            copy = d;
        }
        c_.save(copy);
    }

private:
    // Shows the prompt, then waits for one of `accepted` (or abort), pulling samples meanwhile.
    std::string ask(const std::string& what, json prompt, const std::function<void()>& meanwhile,
                    const std::vector<std::string>& accepted) {
        json copy;
        {
            std::lock_guard<std::mutex> lock(c_.mu_);
            j_->waiting_for = what;
            j_->answer.clear();
            j_->doc["state"] = "waiting";
            j_->doc["prompt"] = std::move(prompt);
            j_->doc["accepts"] = accepted;
            j_->doc["accepts"].push_back("abort");
            copy = j_->doc;
        }
        c_.save(copy);
        std::string answer;
        for (;;) {
            {
                std::unique_lock<std::mutex> lock(c_.mu_);
                j_->cv.wait_for(lock, std::chrono::milliseconds(static_cast<int>(c_.hooks_.pull_period_s * 1000)),
                                [&] { return !j_->answer.empty() || j_->cancel.load(); });
                if (j_->cancel.load()) throw commission::Aborted("aborted by the operator");
                if (!j_->answer.empty()) {
                    answer = j_->answer;
                    j_->answer.clear();
                    j_->waiting_for.clear();
                    j_->doc["state"] = "running";
                    j_->doc["prompt"] = nullptr;
                    j_->doc["accepts"] = json::array({"abort"});
                    copy = j_->doc;
                    break;
                }
            }
            if (meanwhile) meanwhile();
        }
        c_.save(copy);
        return answer;
    }

    Commissioning& c_;
    std::shared_ptr<Job> j_;
    int n_ = 0;
};

// The operator with a checkpoint after each step: the procedure tells us through progress().
// A review's figures also carry the step's fitted-against-measured plot (`plot`, as the report's),
// so the operator sees the fit before accepting it.
namespace {
class CheckpointingOperator final : public commission::Operator {
public:
    CheckpointingOperator(commission::Operator& inner, std::function<void()> on_step,
                          std::function<json(const std::string&)> plot_of)
        : inner_(inner), on_step_(std::move(on_step)), plot_of_(std::move(plot_of)) {}
    void place(double m, const std::string& p, const std::function<void()>& mw) override { inner_.place(m, p, mw); }
    void fill_hopper(const std::string& p, const std::function<void()>& mw) override { inner_.fill_hopper(p, mw); }
    commission::Verdict review(const std::string& s, const json& f) override {
        json shown = f;
        if (json plot = plot_of_(s); shown.is_object() && plot.is_object()) shown["plot"] = std::move(plot);
        return inner_.review(s, shown);
    }
    void progress(const std::string& step, double f, const std::string& t) override {
        if (step != last_) {
            last_ = step;
            on_step_();
        }
        inner_.progress(step, f, t);
    }

private:
    commission::Operator& inner_;
    std::function<void()> on_step_;
    std::function<json(const std::string&)> plot_of_;
    std::string last_;
};
}  // namespace

Commissioning::Commissioning(store::Store& store, FarmClock clock, CommissioningHooks hooks)
    : store_(store), clock_(std::move(clock)), hooks_(std::move(hooks)) {}

Commissioning::~Commissioning() {
    {
        std::lock_guard<std::mutex> lock(mu_);
        for (auto& [id, j] : running_) {
            j->cancel = true;
            j->cv.notify_all();
        }
    }
    for (auto& t : threads_)
        if (t.joinable()) t.join();
}

void Commissioning::save(const json& job) {
    try {
        store_.put_kv(job_key(job.at("id").get<std::int64_t>()), job.dump(), clock_.now_ms());
    } catch (const std::exception& e) {
        spdlog::error("commissioning job {} not saved: {}", job.value("id", 0), e.what());
    }
}

json Commissioning::load(std::int64_t id) const {
    if (auto kv = store_.get_kv(job_key(id))) return json::parse(kv->value_json);
    throw ApiError::not_found("no commissioning job " + std::to_string(id));
}

void Commissioning::start() {
    std::int64_t next = 1;
    if (auto kv = store_.get_kv(kNextIdKey)) next = json::parse(kv->value_json).get<std::int64_t>();
    for (std::int64_t id = 1; id < next; ++id) {
        auto kv = store_.get_kv(job_key(id));
        if (!kv) continue;
        json j = json::parse(kv->value_json);
        if (finished(j.value("state", ""))) continue;
        // the previous run ended in the middle of it: end it here, the unit safe
        j["state"] = "aborted";
        j["error"] = "the gateway stopped during " + j.value("step", std::string("the job")) +
                     "; the unit is stopped and its previous configuration put back";
        j["prompt"] = nullptr;
        j["accepts"] = json::array();
        j["ended_at"] = format_utc(clock_.now_ms());
        save(j);
        std::lock_guard<std::mutex> lock(mu_);
        threads_.emplace_back([this, j] { abort_left_over(j); });
    }
}

void Commissioning::abort_left_over(json j) {
    // the bridge may not be back yet: try for a while, then say so
    const std::string bus = j.value("bus", "");
    const int unit = j.value("unit_id", 0);
    const std::vector<uint16_t> prev = image_from(j.value("previous_image", json::array()));
    const bool changed = j.value("changed", false);
    std::string outcome;
    for (int attempt = 0; attempt < 60; ++attempt) {
        try {
            auto regs = hooks_.registers(bus, unit);
            commission::LinkHooks lh;
            lh.now_s = [] { return 0.0; };
            lh.wait_s = [](double s) { std::this_thread::sleep_for(std::chrono::duration<double>(s)); };
            commission::RegisterLink link(*regs, lh);
            link.stop_unit();
            try {
                link.stop_recording();
            } catch (const std::exception&) {}
            // changed since the job read it (the gateway may have died right after a commit, before
            // it noted it): the unit's generation says
            uint32_t gen = 0;
            link.read_configuration(gen);
            if (!prev.empty() && (changed || gen != j.value("previous_generation", 0u))) {
                const commission::CommitOutcome c =
                    j.value("was_blank", false) ? link.factory_reset() : link.write_configuration(prev);
                outcome = c.ok ? std::string(j.value("was_blank", false) ? "back to its factory state, not configured"
                                                                         : "previous configuration put back") +
                                     " (generation " + std::to_string(c.generation) + ")"
                               : "previous configuration NOT put back: " + c.reason;
            } else {
                outcome = "its configuration was not changed";
            }
            break;
        } catch (const std::exception& e) {
            outcome = std::string("unit not reachable to put its configuration back: ") + e.what();
            std::this_thread::sleep_for(std::chrono::seconds(1));
        }
    }
    j["cleanup"] = outcome;
    save(j);
    if (hooks_.event)
        hooks_.event(
            j.value("dispenser", ""), true,
            "commissioning job " + std::to_string(j.value("id", 0)) + " aborted by a gateway restart: " + outcome);
}

json Commissioning::list(const std::optional<std::string>& dispenser) const {
    std::int64_t next = 1;
    if (auto kv = store_.get_kv(kNextIdKey)) next = json::parse(kv->value_json).get<std::int64_t>();
    json items = json::array();
    for (std::int64_t id = next - 1; id >= 1 && items.size() < 200; --id) {
        auto kv = store_.get_kv(job_key(id));
        if (!kv) continue;
        json j = json::parse(kv->value_json);
        if (dispenser && j.value("dispenser", "") != *dispenser) continue;
        j.erase("previous_image");
        j.erase("report");
        items.push_back(j);
    }
    {
        // the live state of running jobs is newer than what was last saved
        std::lock_guard<std::mutex> lock(mu_);
        for (auto& it : items)
            if (auto r = running_.find(it.value("id", 0)); r != running_.end()) {
                it = r->second->doc;
                it.erase("previous_image");
                it.erase("report");
            }
    }
    return {{"items", items}, {"next_cursor", nullptr}};
}

json Commissioning::get(std::int64_t id) const {
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (auto r = running_.find(id); r != running_.end()) {
            json j = r->second->doc;
            j.erase("previous_image");
            j.erase("report");
            return j;
        }
    }
    json j = load(id);
    j.erase("previous_image");
    j.erase("report");
    return j;
}

json Commissioning::report(std::int64_t id) const {
    const json j = load(id);
    if (!j.contains("report"))
        throw ApiError::conflict("commissioning job " + std::to_string(id) + " has no report yet (" +
                                 j.value("state", "") + ")");
    return j.at("report");
}

bool Commissioning::busy(const std::string& dispenser) const {
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& [id, j] : running_)
        if (j->doc.value("dispenser", "") == dispenser) return true;
    return false;
}

json Commissioning::create(const json& body, const farm::Farm& farm, const std::string& by) {
    const std::string id = body.at("dispenser").get<std::string>();
    const farm::Dispenser* d = farm.find_dispenser(id);
    if (!d) throw ApiError::bad_request("/dispenser", "no dispenser '" + id + "' (see GET /api/v1/dispensers)");
    commission::CommissionPlan plan;
    if (body.value("pipeline", "best") == "paper") plan.pipeline = Pipeline::kPaper;
    if (auto m = body.find("masses_g"); m != body.end()) plan.masses_g = m->get<std::vector<double>>();
    plan.hold_s = body.value("hold_s", plan.hold_s);
    plan.calibration.paper_ga = body.value("paper_solver", "lm") == "ga";
    if (auto t = body.find("trial_targets_g"); t != body.end()) plan.trial_targets_g = t->get<std::vector<double>>();
    if (auto t = body.find("verify_targets_g"); t != body.end()) plan.verify_targets_g = t->get<std::vector<double>>();
    plan.hopper_capacity_g = d->hopper_capacity_g;
    if (plan.masses_g.size() < 2)
        throw ApiError::bad_request("/masses_g", "give at least two known masses (e.g. [0, 100, 250, 500])");

    std::shared_ptr<Job> job = std::make_shared<Job>();
    {
        std::lock_guard<std::mutex> lock(mu_);
        for (const auto& [jid, j] : running_) {
            if (j->doc.value("dispenser", "") == id)
                throw ApiError::conflict("dispenser '" + id + "' is being commissioned already (job " +
                                         std::to_string(jid) + ")");
            if (j->doc.value("bus", "") == d->bus)
                throw ApiError::conflict("bus '" + d->bus + "' has a commissioning running (job " +
                                         std::to_string(jid) + ", dispenser " + j->doc.value("dispenser", "") +
                                         "): one at a time per line, so the other units keep their poll rate");
        }
        std::int64_t next = 1;
        if (auto kv = store_.get_kv(kNextIdKey)) next = json::parse(kv->value_json).get<std::int64_t>();
        store_.put_kv(kNextIdKey, json(next + 1).dump(), clock_.now_ms());
        job->doc = {{"id", next},
                    {"dispenser", id},
                    {"bus", d->bus},
                    {"unit_id", d->unit_id},
                    {"state", "running"},
                    {"step", "prepare"},
                    {"progress", {{"fraction", 0}, {"text", "reading the unit's configuration"}}},
                    {"prompt", nullptr},
                    {"accepts", json::array({"abort"})},
                    {"plan", plan.to_json()},
                    {"created_at", format_utc(clock_.now_ms())},
                    {"by", by}};
        running_[next] = job;
        save(job->doc);
        threads_.emplace_back([this, job, plan] {
            try {
                auto regs = hooks_.registers(job->doc.value("bus", ""), job->doc.value("unit_id", 0));
                const std::string disp = job->doc.value("dispenser", "");
                const std::string who =
                    "commissioning #" + std::to_string(job->doc.value("id", 0)) + " (" + job->doc.value("by", "") + ")";
                commission::LinkHooks lh;
                lh.now_s = [] {
                    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
                };
                lh.wait_s = [](double s) { std::this_thread::sleep_for(std::chrono::duration<double>(s)); };
                commission::RegisterLink* unit = nullptr;  // the link below, once made
                lh.dose = [this, disp, who, &unit](double t, ControllerKind k, double timeout,
                                                   const std::function<void()>& mw) {
                    commission::DoseOutcomeOnLink r = hooks_.dose(disp, t, k, timeout, mw, who);
                    // the next step (a commit, another dose) needs the unit with its tray back
                    if (unit != nullptr) wait_until_released(*unit, mw);
                    return r;
                };
                commission::RegisterLink link(*regs, lh);
                unit = &link;
                JobOperator op(*this, job);
                commission::Commissioner* cp = nullptr;
                CheckpointingOperator cop(
                    op,
                    [&] {
                        if (cp != nullptr) op.checkpoint(cp->record());
                    },
                    [&](const std::string& step) {
                        // the record's plots are named calibration and step (the step test's)
                        const json& plots = cp != nullptr ? cp->record().plot : json();
                        const std::string key = step == "identification" ? "step" : step;
                        return plots.is_object() && plots.contains(key) ? plots.at(key) : json();
                    });
                commission::Commissioner c(link, cop, plan, &job->cancel);
                cp = &c;
                c.run();
                op.checkpoint(c.record());
                json rep = c.record().to_json();
                rep["plot"] = c.record().plot;
                rep["plan"] = plan.to_json();
                json copy;
                {
                    std::lock_guard<std::mutex> lock(mu_);
                    job->doc["state"] = "done";
                    job->doc["progress"] = {{"fraction", 1}, {"text", "commissioned and verified"}};
                    job->doc["report"] = rep;
                    job->doc["summary"] = {{"calibration", rep["calibration"]},
                                           {"identification", rep["identification"]},
                                           {"verification", rep["verification"]},
                                           {"generation", c.record().final_generation}};
                    job->doc["accepts"] = json::array({"rollback"});
                    job->doc["ended_at"] = format_utc(clock_.now_ms());
                    copy = job->doc;
                }
                save(copy);
                if (hooks_.event)
                    hooks_.event(
                        disp, false,
                        "dispenser " + disp + " commissioned (job " + std::to_string(copy.value("id", 0)) + ")");
            } catch (const std::exception& e) {
                const bool aborted = dynamic_cast<const commission::Aborted*>(&e) != nullptr;
                json copy;
                {
                    std::lock_guard<std::mutex> lock(mu_);
                    job->doc["state"] = aborted ? "aborted" : "failed";
                    job->doc["error"] = e.what();
                    job->doc["prompt"] = nullptr;
                    job->doc["accepts"] = json::array();
                    job->doc["cleanup"] = "the unit was stopped and its previous configuration put back";
                    job->doc["ended_at"] = format_utc(clock_.now_ms());
                    copy = job->doc;
                }
                save(copy);
                spdlog::warn("commissioning job {} {}: {}", copy.value("id", 0), copy.value("state", ""), e.what());
                if (hooks_.event)
                    hooks_.event(copy.value("dispenser", ""), true,
                                 "commissioning job " + std::to_string(copy.value("id", 0)) + " " +
                                     copy.value("state", "") + ": " + e.what());
            }
            std::lock_guard<std::mutex> lock(mu_);
            running_.erase(job->doc.value("id", 0));
        });
        return job->doc;
    }
}

json Commissioning::action(std::int64_t id, const json& body, const std::string& by) {
    const std::string a = body.at("action").get<std::string>();
    {
        std::lock_guard<std::mutex> lock(mu_);
        if (auto r = running_.find(id); r != running_.end()) {
            Job& j = *r->second;
            if (a == "abort") {
                j.cancel = true;
                j.doc["abort_requested_by"] = by;
                j.cv.notify_all();
                json out = j.doc;
                out.erase("previous_image");
                return out;
            }
            if (a == "rollback")
                throw ApiError::conflict("commissioning job " + std::to_string(id) +
                                         " is still running: abort it instead");
            const bool fits = (j.waiting_for == "place" || j.waiting_for == "fill_hopper") ? a == "next"
                              : j.waiting_for == "review" ? (a == "accept" || a == "redo")
                                                          : false;
            if (!fits)
                throw ApiError::conflict("commissioning job " + std::to_string(id) + " is not waiting for '" + a + "'" +
                                         (j.waiting_for.empty() ? " (it is working: wait for its prompt)"
                                                                : " (it waits for " + j.waiting_for + ")"));
            j.answer = a;
            j.cv.notify_all();
            json out = j.doc;
            out.erase("previous_image");
            return out;
        }
    }
    json j = load(id);
    const std::string st = j.value("state", "");
    if (a != "rollback")
        throw ApiError::conflict("commissioning job " + std::to_string(id) + " is " + st + ": nothing to " + a);
    if (st != "done")
        throw ApiError::conflict("commissioning job " + std::to_string(id) + " is " + st +
                                 ": only a finished commissioning can be rolled back");
    const std::vector<uint16_t> prev = image_from(j.value("previous_image", json::array()));
    if (prev.empty())
        throw ApiError::conflict("commissioning job " + std::to_string(id) + " kept no previous configuration");
    // only the last commissioning of a dispenser can be rolled back: an older one's "previous"
    // is no longer what ran before the current configuration
    const json newer = list(j.value("dispenser", std::string()));
    for (const auto& o : newer["items"])
        if (o.value("id", 0) > id && o.value("state", "") == "done")
            throw ApiError::conflict("dispenser " + j.value("dispenser", "") + " was commissioned again since (job " +
                                     std::to_string(o.value("id", 0)) + "): roll that one back instead");
    if (busy(j.value("dispenser", "")))
        throw ApiError::conflict("dispenser '" + j.value("dispenser", "") + "' is being commissioned");
    commission::CommitOutcome c;
    try {
        auto regs = hooks_.registers(j.value("bus", ""), j.value("unit_id", 0));
        commission::LinkHooks lh;
        lh.now_s = [] { return 0.0; };
        lh.wait_s = [](double s) { std::this_thread::sleep_for(std::chrono::duration<double>(s)); };
        commission::RegisterLink link(*regs, lh);
        // a unit that arrived blank goes back to its factory state (its blank image cannot be committed)
        c = j.value("was_blank", false) ? link.factory_reset() : link.write_configuration(prev);
    } catch (const std::exception& e) {
        throw ApiError::unavailable(std::string("the unit cannot be reached to roll back: ") + e.what());
    }
    if (!c.ok) throw ApiError::conflict("the unit refused its previous configuration: " + c.reason);
    j["state"] = "rolled_back";
    j["rolled_back_by"] = by;
    j["rolled_back_at"] = format_utc(clock_.now_ms());
    j["rolled_back_generation"] = c.generation;
    j["accepts"] = json::array();
    save(j);
    if (hooks_.event)
        hooks_.event(j.value("dispenser", ""), true,
                     "dispenser " + j.value("dispenser", "") + ": commissioning job " + std::to_string(id) +
                         " rolled back by " + by);
    j.erase("previous_image");
    j.erase("report");
    return j;
}

}  // namespace feeder::service
