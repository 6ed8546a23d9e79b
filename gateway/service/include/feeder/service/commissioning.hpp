// The commissioning component: one job per dispenser taking it from blank to verified over its bus line, resumable across restarts.
//
// A job runs commission::Commissioner on its own thread, with a link over the unit's registers
// (the bridge's register tunnel) and the ordinary dose path, and an operator that is this
// component's job state: a prompt ("place 250 g", "fill the hopper", "review the fit") that
// the REST API answers with an action. One job at a time per bus line, so the line budget of
// the other units holds. Every change of a job is written to the store before it is shown, so a
// gateway killed at any point finds it there: a job that was running is then ended `aborted`
// on the next start, the unit stopped and its previous configuration put back.
//
// Lock: mu_ is a leaf (held only inside this component's methods, never while calling out to a
// unit, the dose path or the store's other users); the job threads take it briefly.
#pragma once
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>

#include "feeder/bus/register_port.hpp"
#include "feeder/commission/register_link.hpp"
#include "feeder/farm/farm.hpp"
#include "feeder/service/farm_clock.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

struct CommissioningHooks {
    // The registers of a unit (the bridge's tunnel); throws std::runtime_error when none reaches it.
    std::function<std::unique_ptr<commission::Registers>(const std::string& bus, int unit)> registers;
    // A dose through the dispatcher (recorded in the history, exactly once), to its end.
    std::function<commission::DoseOutcomeOnLink(const std::string& dispenser, double target_g, ControllerKind k,
                                                double timeout_s, const std::function<void()>& meanwhile,
                                                const std::string& by)>
        dose;
    // Events for the operator (severity info/warning, text).
    std::function<void(const std::string& dispenser, bool warning, const std::string& text)> event;
    // How long the link waits between pulls (real time); tests shorten it.
    double pull_period_s = 0.2;
};

// A unit's registers through the bridge's register tunnel: each request waits up to `timeout`
// and is sent once more after a timeout (every commissioning request may be repeated: reads,
// writes of the same values, a commit of the same CRC).
std::unique_ptr<commission::Registers> tunnel_registers(bus::RegisterPort& port, std::string bus, int unit,
                                                        std::chrono::milliseconds timeout = std::chrono::seconds(3));

// A dose through the dispatcher ends at the unit's final result, before the tray release that
// follows a delivered dose; until the tray is back the unit reports mode dosing and refuses a
// configuration commit or another dose. Waits for that (at most max_s of link time, calling
// `meanwhile` at each poll); returns whether the unit was free in time.
bool wait_until_released(commission::UnitLink& link, const std::function<void()>& meanwhile, double max_s = 40.0);

class Commissioning {
public:
    Commissioning(store::Store& store, FarmClock clock, CommissioningHooks hooks);
    ~Commissioning();  // aborts running jobs (the unit is stopped, its configuration put back) and joins them
    Commissioning(const Commissioning&) = delete;
    Commissioning& operator=(const Commissioning&) = delete;

    // After a restart: jobs the previous run left unfinished are ended aborted (in the
    // background: the unit is stopped and its previous configuration written back once reachable).
    void start();

    nlohmann::json list(const std::optional<std::string>& dispenser) const;
    nlohmann::json get(std::int64_t id) const;
    nlohmann::json report(std::int64_t id) const;
    // body: CommissioningJobRequest. Throws api::ApiError (404 no dispenser, 409 busy line or unit).
    nlohmann::json create(const nlohmann::json& body, const farm::Farm& farm, const std::string& by);
    // body: {action: next | accept | redo | abort | rollback}. 409 when the job is not waiting for it.
    nlohmann::json action(std::int64_t id, const nlohmann::json& body, const std::string& by);
    // A job runs for this dispenser: the scheduler leaves it out of meals.
    bool busy(const std::string& dispenser) const;

private:
    struct Job;
    class JobOperator;
    void run(const std::shared_ptr<Job>& j);
    void abort_left_over(nlohmann::json job);
    void save(const nlohmann::json& job);  // under no lock but the store's
    nlohmann::json load(std::int64_t id) const;

    store::Store& store_;
    FarmClock clock_;
    CommissioningHooks hooks_;
    mutable std::mutex mu_;
    std::map<std::int64_t, std::shared_ptr<Job>> running_;
    std::vector<std::thread> threads_;
};

}  // namespace feeder::service
