// The gateway core: the farm model, the meal scheduler and the dose dispatcher behind the API's Service port.
//
// One object owns the running farm: the model (from the config file, then as edited through the
// API and kept in the store), the store, the live state of every dispenser as the bridges report
// it, and the link to the bridges. Every public call takes one mutex, so the API's io threads, the
// scheduler tick and the bridges' reports (posted by the DDS link) see one consistent state.
//
// Exactly-once, end to end: a meal occurrence is claimed in the store before anything is dosed
// (pond, meal, local date unique); each dose is written `pending` before its command goes out; a
// command is only ever re-sent with the same id (the bridge and the unit run an id once); a
// restart re-sends what was not final, so nothing is lost and nothing doses twice.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "feeder/api/service.hpp"
#include "feeder/bus/bridge.hpp"
#include "feeder/farm/config.hpp"
#include "feeder/planner/plan.hpp"
#include "feeder/service/dose_link.hpp"
#include "feeder/service/meal_calendar.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

// The farm's clock: real time, or a simulated day that runs `scale` times faster from `start`
// (tests and the demo). Doses still take their physical time on the dispensers.
class FarmClock {
public:
    FarmClock();                                  // real time
    FarmClock(TimeMs start_ms, double scale);     // simulated
    // A clock that moves only when told (tests); copies share the time.
    static FarmClock manual(TimeMs start_ms);
    void set_ms(TimeMs t) const { if (manual_) manual_->store(t); }
    TimeMs now_ms() const;
    double scale() const { return scale_; }

private:
    std::shared_ptr<std::atomic<TimeMs>> manual_;
    TimeMs start_ms_ = 0;
    std::int64_t steady_start_ns_ = 0;
    double scale_ = 1.0;
    bool simulated_ = false;
};

struct CoreOptions {
    std::filesystem::path config_path;  // the farm config file (feeder-farm/1)
    std::filesystem::path data_dir;     // gateway.db lives here
    bool reset_farm = false;            // use the config file even if the store holds an edited model
    FarmClock clock;
    // A sent dose with no word from the bridge this long raises a warning (real time).
    std::int64_t dose_answer_timeout_ms = 60'000;
    // An unfinished dose older than this at start-up is not sent again: it is waited for, then lost.
    std::int64_t resend_max_age_ms = 10 * 60'000;
    // Farm-time look-back when the store has no scheduler mark (first start): meals before are ignored.
    std::int64_t first_start_lookback_ms = 0;
};

class GatewayCore final : public api::Service, public bus::BridgeSink {
public:
    // Loads the farm (config file or the kept model), opens the store, seeds users from the config.
    // Throws std::runtime_error with every config error listed (pointer: message).
    explicit GatewayCore(CoreOptions options);
    ~GatewayCore() override;

    // The link to the bridges; set before start(). Not owned.
    void set_link(DoseLink* link);
    // Reconciles unfinished doses and meals of an earlier run, then schedules from now on.
    void start();
    // The scheduler and the watchdogs; call about once a second (real time).
    void tick();

    // ---- bus::BridgeSink: the bridges' reports (called on the core's executor) -------------------
    void on_unit_identity(const bus::UnitIdentityMsg&) override;
    void on_unit_state(const bus::UnitStateMsg&) override;
    void on_dose_progress(const bus::DoseProgressMsg&) override;
    void on_dose_result(const bus::DoseResultMsg&) override;
    void on_bus_health(const bus::BusHealthMsg&) override;
    void on_event(const bus::BridgeEvent&) override;

    // ---- api::Service --------------------------------------------------------------------------
    api::json get_farm() const override;
    api::json patch_farm(const api::json& merge_patch, const api::Principal& who) override;
    api::json list_ponds() const override;
    api::json get_pond(const std::string& pond) const override;
    api::json patch_pond(const std::string& pond, const api::json& merge_patch, const api::Principal& who) override;
    api::json set_pond_paused(const std::string& pond, bool paused, const std::string& reason,
                              const api::Principal& who) override;
    api::json post_sampling(const std::string& pond, const api::json& body, const api::Principal& who) override;
    api::json list_zones(const std::optional<std::string>& pond) const override;
    api::json get_zone(const std::string& zone) const override;
    api::json set_zone_override(const std::string& zone, const api::json& body, const api::Principal& who) override;
    api::json clear_zone_override(const std::string& zone, const api::Principal& who) override;
    api::json list_dispensers() const override;
    api::json get_dispenser(const std::string& id) const override;
    api::json add_dispenser(const api::json& body, const api::Principal& who) override;
    api::json patch_dispenser(const std::string& id, const api::json& merge_patch, const api::Principal& who) override;
    void remove_dispenser(const std::string& id, const api::Principal& who) override;
    api::json refill_dispenser(const std::string& id, const api::json& body, const api::Principal& who) override;
    api::json get_plan(const std::string& pond, const std::string& date) const override;
    api::json list_meals(const api::ListQuery& q) const override;
    api::json list_doses(const api::ListQuery& q) const override;
    api::json get_dose(std::uint32_t id) const override;
    api::json create_manual_dose(const api::json& body, const api::Principal& who) override;
    api::json stop_all(const api::json& body, const api::Principal& who) override;
    api::json list_observations(const api::ListQuery& q) const override;
    api::json post_observation(const api::json& body, const api::Principal& who) override;
    api::json list_events(const api::ListQuery& q) const override;
    api::json ack_event(std::int64_t id, const api::Principal& who) override;
    api::json list_audit(const api::ListQuery& q) const override;
    void audit(const api::Principal& who, const std::string& method, const std::string& path, int status,
               const std::string& summary) override;
    api::json list_calibration_jobs(const api::ListQuery& q) const override;
    api::json get_calibration_job(std::int64_t id) const override;
    api::json create_calibration_job(const api::json& body, const api::Principal& who) override;
    api::json calibration_action(std::int64_t id, const api::json& body, const api::Principal& who) override;
    api::json report_feed(const api::ListQuery& q, const std::string& group) const override;
    api::json report_fcr(const std::optional<std::string>& pond) const override;
    std::string export_doses_csv(const api::ListQuery& q) const override;
    std::optional<api::Principal> authenticate(const std::string& bearer_token) const override;
    api::json list_users() const override;
    api::json create_user(const api::json& body, const api::Principal& who) override;
    void remove_user(const std::string& name, const api::Principal& who) override;
    api::json health() const override;
    std::string metrics_text() const override;
    void set_stream(StreamFn fn) override;
    api::json stream_snapshot() const override;

    // For tests and the demo.
    store::Store& store() { return *store_; }
    TimeMs now_ms() const { return options_.clock.now_ms(); }
    std::string whoami_role(const api::Principal& p) const;

private:
    struct LiveUnit {
        bool seen = false, online = false, compatible = true;
        bus::UnitStateMsg last;
        TimeMs updated_ms = 0;          // farm time of the last report
        std::uint32_t fault_bits = 0;   // as last reported
        std::optional<std::int64_t> fault_event, offline_event;  // active alarms of this unit
        std::optional<double> hopper_g;  // from the unit; refill sets it until the unit reports
        std::int64_t sampled_steady_ms = -1'000'000;  // last state history row (real time)
        std::int64_t streamed_steady_ms = -1'000'000;  // last unit_state stream message (real time)
        std::uint16_t streamed_mode = 0xFFFF, streamed_dose_state = 0xFFFF;
        std::uint32_t streamed_faults = 0xFFFFFFFF;
        bool streamed_online = false;
        // the unit's current or last dose, from DoseProgress / DoseResult (UnitState has no progress)
        std::uint32_t dose_id = 0;
        double progress_pct = 0;
        std::string dose_status;
    };
    struct DoseWatch {
        std::int64_t sent_steady_ms = 0;  // real time of the (last) send
        bool warned = false;
        bool heard = false;  // progress or result seen
        bool running_marked = false;
        std::int64_t progress_saved_steady_ms = -1'000'000;  // progress is written at most every 2 s
    };
    struct PondRuntime {
        bool paused = false;
        std::string paused_reason;
    };
    using Lock = std::unique_lock<std::mutex>;
    using Messages = std::vector<api::json>;

    // all of these run with mu_ held
    void load_farm_locked();
    void persist_farm_locked(const farm::Farm& f);
    void apply_farm_locked(farm::Farm f);
    void persist_runtime_locked();
    const farm::Dispenser* dispenser_by_address(const std::string& bus, int unit) const;
    planner::PlanInputs plan_inputs_locked(const std::string& pond, TimeMs now_ms) const;
    void run_due_meals_locked(TimeMs now_ms, Messages& out);
    void run_meal_locked(const MealDecision& d, TimeMs now_ms, Messages& out);
    void ensure_meal_doses_locked(std::int64_t meal_run, const api::json& plan_meal, const std::string& pond,
                                  TimeMs now_ms, Messages& out);
    void finish_meal_if_done_locked(std::int64_t meal_run, TimeMs now_ms, Messages& out);
    store::DoseRecord create_and_send_locked(const store::NewDose& d, Messages& out);
    void send_locked(const store::DoseRecord& d);
    void watch_doses_locked(Messages& out);
    void refill_check_locked(TimeMs now_ms, Messages& out);
    std::int64_t event_locked(store::Severity sev, const std::string& kind, const std::string& text,
                              std::optional<std::string> pond, std::optional<std::string> dispenser,
                              std::optional<std::uint32_t> dose, Messages& out);
    void emit(Messages& msgs);

    api::json pond_json_locked(const farm::Pond& p) const;
    api::json zone_json_locked(const farm::Pond& p, const farm::Zone& z) const;
    api::json dispenser_json_locked(const farm::Dispenser& d) const;
    api::json dose_json(const store::DoseRecord& d) const;
    api::json meal_json(const store::MealRunRecord& m) const;
    api::json event_json(const store::EventRecord& e) const;
    std::map<std::string, double> zone_weights_locked(const farm::Pond& p, TimeMs now_ms) const;
    planner::ZoneEstimator& estimator_locked(const std::string& pond);

    CoreOptions options_;
    mutable std::mutex mu_;
    std::unique_ptr<store::Store> store_;
    farm::Farm farm_;
    std::unique_ptr<MealCalendar> calendar_;
    DoseLink* link_ = nullptr;
    StreamFn stream_;
    std::map<std::string, LiveUnit> units_;  // by dispenser id
    std::map<std::uint32_t, DoseWatch> watch_;
    std::map<std::string, PondRuntime> ponds_rt_;
    mutable std::map<std::string, planner::ZoneEstimator> estimators_;  // by pond
    std::map<std::string, bus::BusHealthMsg> bus_health_;
    TimeMs last_tick_ms_ = 0;
    TimeMs last_mark_saved_ms_ = 0;
    std::int64_t last_refill_check_steady_ms_ = -1'000'000;
    std::set<std::string> refills_raised_;  // "date/dispenser/meal" already announced
    bool started_ = false;
    // counters for /metrics
    std::uint64_t doses_sent_ = 0, doses_resent_ = 0, doses_final_ = 0, meals_fired_ = 0, meals_held_ = 0,
                  meals_missed_ = 0, reports_ = 0;
};

}  // namespace feeder::service
