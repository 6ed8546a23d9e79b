// LinePlan: the handed-over meals of one line, who owns each, and the line's own feeding within window, holds and caps.
#include "feeder/bus/line_plan.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <stdexcept>
#include <utility>

#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>

namespace feeder::bus {

using nlohmann::json;

LinePlan::LinePlan(std::filesystem::path file, std::string bus, LinePlanOptions o)
    : file_(std::move(file)), bus_(std::move(bus)), opt_(o) {
    load();
}

void LinePlan::load() {
    std::ifstream in(file_);
    if (!in) return;  // no plan yet
    json j;
    try {
        in >> j;
    } catch (const std::exception& e) {
        // written by rename only, so a torn file is not ours: refuse to guess
        throw std::runtime_error("line plan " + file_.string() + " unreadable (" + e.what() +
                                 "): move it away; the gateway hands the plan over again when it is up");
    }
    if (auto c = j.find("clock"); c != j.end()) {
        have_clock_ = true;
        clock_farm_ms_ = c->at("farm_ms").get<int64_t>();
        clock_system_ms_ = c->at("system_ms").get<int64_t>();
        clock_scale_ = c->at("scale").get<double>();
    }
    for (const auto& h : j.value("holds", json::array()))
        holds_[h.at("pond").get<std::string>()] = {h.at("held").get<bool>(), h.value("reason", "")};
    for (const auto& mj : j.value("meals", json::array())) {
        Meal m;
        m.key = mj.at("key").get<std::string>();
        m.pond = mj.at("pond").get<std::string>();
        m.local_date = mj.at("local_date").get<std::string>();
        m.start_ms = mj.at("start_ms").get<int64_t>();
        m.grace_ms = mj.at("grace_ms").get<int64_t>();
        m.window_end_ms = mj.at("window_end_ms").get<int64_t>();
        m.meal_doses = mj.at("meal_doses").get<int>();
        m.meal_cap = mj.at("meal_cap").get<double>();
        m.day_cap = mj.at("day_cap").get<double>();
        m.claim = mj.value("claim", "");
        m.line = mj.value("line", false);
        m.ended = mj.value("ended", false);
        m.why = mj.value("why", "");
        for (const auto& dj : mj.at("doses")) {
            Dose d;
            d.in.unit = dj.at("unit").get<int>();
            d.in.dose_id = dj.at("dose_id").get<uint32_t>();
            d.in.target_mg = dj.at("target_mg").get<int32_t>();
            d.in.controller = dj.at("controller").get<uint16_t>();
            d.in.flags = dj.at("flags").get<uint16_t>();
            d.in.pond = m.pond;
            d.in.meal_key = m.key;
            d.in.local_date = m.local_date;
            d.started = dj.value("started", false);
            d.ended = dj.value("ended", false);
            m.doses[d.in.dose_id] = d;
        }
        meals_[m.key] = std::move(m);
    }
}

void LinePlan::save_locked() const {
    json j;
    if (have_clock_)
        j["clock"] = {{"farm_ms", clock_farm_ms_}, {"system_ms", clock_system_ms_}, {"scale", clock_scale_}};
    j["holds"] = json::array();
    for (const auto& [pond, h] : holds_)
        j["holds"].push_back({{"pond", pond}, {"held", h.first}, {"reason", h.second}});
    j["meals"] = json::array();
    for (const auto& [key, m] : meals_) {
        json doses = json::array();
        for (const auto& [id, d] : m.doses)
            doses.push_back({{"unit", d.in.unit},
                             {"dose_id", id},
                             {"target_mg", d.in.target_mg},
                             {"controller", d.in.controller},
                             {"flags", d.in.flags},
                             {"started", d.started},
                             {"ended", d.ended}});
        j["meals"].push_back({{"key", key},
                              {"pond", m.pond},
                              {"local_date", m.local_date},
                              {"start_ms", m.start_ms},
                              {"grace_ms", m.grace_ms},
                              {"window_end_ms", m.window_end_ms},
                              {"meal_doses", m.meal_doses},
                              {"meal_cap", m.meal_cap},
                              {"day_cap", m.day_cap},
                              {"claim", m.claim},
                              {"line", m.line},
                              {"ended", m.ended},
                              {"why", m.why},
                              {"doses", doses}});
    }
    // write, fsync, rename: a reader (the next run) sees the old plan or the new one, never half
    const auto tmp = file_.string() + ".tmp";
    const std::string text = j.dump();
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    if (fd < 0) throw std::runtime_error("line plan: cannot write " + tmp);
    std::size_t off = 0;
    while (off < text.size()) {
        const ssize_t n = ::write(fd, text.data() + off, text.size() - off);
        if (n <= 0) {
            ::close(fd);
            throw std::runtime_error("line plan: write of " + tmp + " failed");
        }
        off += static_cast<std::size_t>(n);
    }
    const bool synced = ::fsync(fd) == 0;
    ::close(fd);
    if (!synced || std::rename(tmp.c_str(), file_.c_str()) != 0)
        throw std::runtime_error("line plan: cannot replace " + file_.string());
}

void LinePlan::on_planned(const PlannedDoseIn& d) {
    std::lock_guard<std::mutex> g(mu_);
    Meal& m = meals_[d.meal_key];
    if (m.key.empty()) {
        m.key = d.meal_key;
        m.pond = d.pond;
        m.local_date = d.local_date;
        // the claim may come before the plan (two topics, no order between them)
        if (auto c = early_claims_.find(d.meal_key); c != early_claims_.end()) {
            m.claim = c->second;
            early_claims_.erase(c);
        }
    }
    if (m.ended || m.line) return;  // decided: a late sample changes nothing
    m.start_ms = d.start_ms;
    m.grace_ms = d.grace_ms;
    m.window_end_ms = d.window_end_ms;
    m.meal_doses = d.meal_doses;
    m.meal_cap = d.meal_cap;
    m.day_cap = d.day_cap;
    Dose& x = m.doses[d.dose_id];
    if (x.started || x.ended) return;
    x.in = d;
    save_locked();
}

void LinePlan::on_claim(const std::string& meal_key, const std::string& decision) {
    std::lock_guard<std::mutex> g(mu_);
    auto it = meals_.find(meal_key);
    if (it == meals_.end()) {
        // a meal not handed over (yet): kept in memory only, the gateway's claims are transient-local
        if (early_claims_.size() < 1000) early_claims_[meal_key] = decision;
        return;
    }
    if (it->second.claim == decision) return;
    it->second.claim = decision;
    save_locked();
}

void LinePlan::on_hold(const std::string& pond, bool held, const std::string& reason) {
    std::lock_guard<std::mutex> g(mu_);
    auto& h = holds_[pond];
    if (h.first == held && h.second == reason) return;
    h = {held, reason};
    save_locked();
}

void LinePlan::on_heartbeat(int64_t farm_ms, double scale, int64_t steady_ms, int64_t system_ms) {
    std::lock_guard<std::mutex> g(mu_);
    last_beat_steady_ms_ = steady_ms;
    const bool first = !have_clock_ || scale != clock_scale_;
    have_clock_ = true;
    clock_farm_ms_ = farm_ms;
    clock_system_ms_ = system_ms;
    clock_scale_ = scale > 0 ? scale : 1.0;
    // kept for a restart while the gateway is down; every 10 s is enough (the clock only drifts)
    if (first || system_ms - clock_saved_system_ms_ > 10'000) {
        save_locked();
        clock_saved_system_ms_ = system_ms;
    }
}

std::optional<int64_t> LinePlan::farm_now(int64_t system_ms) const {
    if (!have_clock_) return std::nullopt;
    return clock_farm_ms_ + static_cast<int64_t>(static_cast<double>(system_ms - clock_system_ms_) * clock_scale_);
}

bool LinePlan::gateway_absent(int64_t steady_ms, int64_t grace_ms) const {
    const int64_t since = last_beat_steady_ms_ >= 0 ? last_beat_steady_ms_ : start_steady_ms_;
    if (since < 0) return false;
    const auto grace_real_ms = static_cast<int64_t>(static_cast<double>(grace_ms) / clock_scale_);
    return steady_ms - since > std::max(opt_.min_absent_ms, grace_real_ms);
}

DoseRequest LinePlan::request_of(const Dose& d) const {
    DoseRequest r;
    r.bus = bus_;
    r.unit = d.in.unit;
    r.dose_id = d.in.dose_id;
    r.target_mg = d.in.target_mg;
    r.controller = d.in.controller;
    r.flags = d.in.flags;
    return r;
}

void LinePlan::tick(int64_t steady_ms, int64_t system_ms, LineActions& act) {
    std::lock_guard<std::mutex> g(mu_);
    if (start_steady_ms_ < 0) start_steady_ms_ = steady_ms;
    const auto farm = farm_now(system_ms);
    if (!farm) return;  // never heard a gateway: no clock to feed by
    // meals over for two days are forgotten (their doses stay in the bridge's journal)
    for (auto it = meals_.begin(); it != meals_.end();) {
        if (it->second.ended && it->second.window_end_ms < *farm - 2 * 86'400'000LL) {
            it = meals_.erase(it);
            save_locked();
        } else {
            ++it;
        }
    }
    for (auto& [key, m] : meals_) {
        if (m.ended) continue;
        if (!m.line) {
            if (!m.claim.empty() && m.claim != "line") {
                m.ended = true;
                m.why = "the gateway's: " + m.claim;
                save_locked();
                continue;
            }
            // the line takes a meal the gateway gave back, or one due past its grace while the gateway is away
            const bool due = *farm >= m.start_ms + m.grace_ms;
            if (m.claim != "line" && !(due && gateway_absent(steady_ms, m.grace_ms))) {
                if (*farm > m.window_end_ms) {  // the gateway is here and let it pass: its doses are its own
                    m.ended = true;
                    m.why = "window passed without a claim";
                    save_locked();
                }
                continue;
            }
            m.line = true;
            spdlog::warn("line plan: meal {} taken by the line ({} farm min after its start, gateway {})", key,
                         (*farm - m.start_ms) / 60'000, m.claim == "line" ? "gave it back" : "absent");
            save_locked();
        }
        step_meal_locked(m, *farm, act);
    }
}

void LinePlan::step_meal_locked(Meal& m, int64_t farm_ms, LineActions& act) {
    const auto end_rest = [&](const std::string& why) {
        for (auto& [id, d] : m.doses)
            if (!d.started && !d.ended) {
                act.end_unstarted(request_of(d), why);
                d.ended = true;
            }
    };
    std::string stop_why;
    if (auto h = holds_.find(m.pond); h != holds_.end() && h->second.first)
        stop_why = "held at the line: " + h->second.second;
    else if (farm_ms > m.window_end_ms)
        stop_why = "its window passed before the line could start it";
    else if (static_cast<int>(m.doses.size()) < m.meal_doses)
        stop_why = "the line holds " + std::to_string(m.doses.size()) + " of the meal's " +
                   std::to_string(m.meal_doses) + " doses: not fed on a partial plan";
    if (!stop_why.empty()) {
        end_rest(stop_why);
        m.why = stop_why;
    }
    // per unit: planned and delivered mass in this meal and on its day (any starter)
    std::map<int, double> meal_plan, meal_done, day_plan, day_done;
    std::map<int, bool> busy;
    for (const auto& [key, other] : meals_) {
        if (other.local_date != m.local_date) continue;
        for (const auto& [id, d] : other.doses) {
            day_plan[d.in.unit] += d.in.target_mg;
            const auto got = d.started ? act.delivered_mg(d.in.unit, id) : std::nullopt;
            if (got) day_done[d.in.unit] += *got;
            if (&other == &m) {
                meal_plan[d.in.unit] += d.in.target_mg;
                if (got) meal_done[d.in.unit] += *got;
                if (d.started && !got) busy[d.in.unit] = true;
            }
        }
    }
    bool open = false;
    for (auto& [id, d] : m.doses) {
        const int u = d.in.unit;
        if (d.ended) continue;
        if (d.started) {
            if (!act.delivered_mg(u, id)) open = true;
            continue;
        }
        open = true;
        if (busy[u]) continue;  // the unit's previous dose is not final: the caps need its mass
        std::string why;
        if (meal_done[u] + d.in.target_mg > m.meal_cap * meal_plan[u])
            why = "over the meal cap (" + std::to_string(static_cast<int>(m.meal_cap * 100)) + " % of the plan)";
        else if (day_done[u] + d.in.target_mg > m.day_cap * day_plan[u])
            why = "over the day cap (" + std::to_string(static_cast<int>(m.day_cap * 100)) + " % of the plan)";
        if (!why.empty()) {
            act.end_unstarted(request_of(d), why);
            d.ended = true;
            save_locked();
            continue;
        }
        const SubmitResult r = act.start(request_of(d));
        spdlog::info("line plan: meal {} dose {} on unit {} ({} mg): {}", m.key, id, u, d.in.target_mg, to_string(r));
        if (r == SubmitResult::kUnknownUnit || r == SubmitResult::kUnknownBus || r == SubmitResult::kInvalid)
            d.ended = true;  // never runs here; the gateway's own command gets the refusal with its reason
        else
            d.started = true;
        busy[u] = true;
        save_locked();
    }
    if (!open) {
        m.ended = true;
        if (m.why.empty()) m.why = "fed by the line";
        save_locked();
    }
}

std::vector<std::pair<int, uint32_t>> LinePlan::doses() const {
    std::lock_guard<std::mutex> g(mu_);
    std::vector<std::pair<int, uint32_t>> out;
    for (const auto& [key, m] : meals_)
        for (const auto& [id, d] : m.doses) out.emplace_back(d.in.unit, id);
    return out;
}

std::vector<LinePlan::MealView> LinePlan::meals() const {
    std::lock_guard<std::mutex> g(mu_);
    std::vector<MealView> out;
    for (const auto& [key, m] : meals_) {
        MealView v;
        v.key = key;
        v.state = m.ended ? "ended" : m.line ? "line" : !m.claim.empty() ? "claimed" : "planned";
        v.why = m.why;
        v.doses = static_cast<int>(m.doses.size());
        out.push_back(std::move(v));
    }
    return out;
}

}  // namespace feeder::bus
