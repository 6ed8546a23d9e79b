// The gateway core: the API's Service and the bridges' sink, over the farm editor, scheduler, dispatcher, live units.
//
// The running farm is four components, each with its own lock and typed values between them:
//   FarmEditor     the farm model (immutable snapshots), its edits, the zone model, users
//   MealScheduler  due meals, claims, planning, holds and pauses, refill requests, meal completion
//   DoseDispatcher doses into the store and over the DoseLink, re-sends, the watchdog, results
//   LiveUnits      the units' reports: live state, alarms, hopper estimates, unit_state throttling
//   Commissioning  a job per dispenser from blank to verified over its line (recorder, step test,
//                  trial doses, configuration), its prompts answered over the API
// and the Stream the messages of a call go out on once every lock is released.
//
// Lock order (no deadlock), outermost first:
//   1. MealScheduler::run_mu_   a tick, the start-up, a meal's completion, a manual dose, removing a
//                               dispenser; taken with no other lock held
//   2. one component data lock  FarmEditor, MealScheduler (pond switches), DoseDispatcher, LiveUnits,
//                               Commissioning, Stream: each a leaf, held only inside its own method,
//                               never two at once (a commissioning job's thread calls the dose path
//                               and the units with no lock of its own held)
//   3. the Store's own lock     innermost (one connection, one mutex); the DoseLink calls nothing back
// A component may call the store and the DoseLink with its lock held, never another component. The
// facade holds no lock across calls, and emits an Outbox only once every lock is released.
//
// Exactly-once, end to end: a meal occurrence is claimed in the store before anything is dosed
// (pond, meal, local date unique); each dose is written `pending` before its command goes out; a
// command is only ever re-sent with the same id (the bridge and the unit run an id once); a
// restart re-sends what was not final, so nothing is lost and nothing doses twice.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <utility>

#include "feeder/api/service.hpp"
#include "feeder/bus/bridge.hpp"
#include "feeder/service/commissioning.hpp"
#include "feeder/service/dose_dispatcher.hpp"
#include "feeder/service/dose_link.hpp"
#include "feeder/service/farm_clock.hpp"
#include "feeder/service/farm_editor.hpp"
#include "feeder/service/firmware_rollout.hpp"
#include "feeder/service/live_units.hpp"
#include "feeder/service/meal_calendar.hpp"
#include "feeder/service/meal_scheduler.hpp"
#include "feeder/service/stream.hpp"
#include "feeder/service/webhooks.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

struct CoreOptions {
    std::filesystem::path config_path;  // the farm config file (feeder-farm/1)
    std::filesystem::path data_dir;     // gateway.db lives here
    bool reset_farm = false;            // use the config file even if the store holds an edited model
    int audit_retention_days = 400;     // audit rows older than this are deleted (store::StoreOptions)
    FarmClock clock;
    // A sent dose with no word from the bridge this long raises a warning (real time).
    std::int64_t dose_answer_timeout_ms = 60'000;
    // An unfinished dose older than this at start-up is not sent again: it is waited for, then lost.
    std::int64_t resend_max_age_ms = 10 * 60'000;
    // Farm-time look-back when the store has no scheduler mark (first start): meals before are ignored.
    std::int64_t first_start_lookback_ms = 0;
    // Issue 20: the meals handed to the lines ahead, and the terms of the line feeding them
    // (MealScheduler::Options: ahead 0 = none; on by default).
    std::int64_t handover_ahead_ms = kDefaultHandoverAheadMin * 60'000;
    std::int64_t line_grace_ms = 15 * 60'000;
    std::int64_t line_window_ms = 60 * 60'000;
    double meal_cap = 1.10, day_cap = 1.10;
    std::int64_t line_report_wait_real_ms = 60'000;  // MealScheduler::Options (tests shorten it)
    // Issue 14: the webhook sender's terms (WebhookOptions; the farm name is the model's).
    int webhook_max_attempts = 8;
    std::int64_t webhook_first_retry_ms = 1000;
    std::int64_t webhook_timeout_ms = 5000;
    WebhookPostFn webhook_post = webhook_http_post;  // tests may post elsewhere
    RolloutOptions rollout;                          // issue 18: the firmware roll-out's terms (tests shorten them)
};

class GatewayCore final : public api::Service, public bus::BridgeSink {
public:
    // Loads the farm (config file or the kept model), opens the store, seeds users from the config.
    // Throws std::runtime_error with every config error listed (pointer: message).
    explicit GatewayCore(CoreOptions options);
    ~GatewayCore() override;

    // The link to the bridges; set before start(). Not owned.
    void set_link(DoseLink* link);
    // The core's own thread (issue 16): `post` runs a function there, after the calls queued before it. With it,
    // a dose result is queued for the store's group commit and its effects (the unit's state, the stream, the
    // meal) follow on that thread once committed (take_results), so the core never waits for a result's fsync.
    // Without it (the default: tests, tools), on_dose_result waits for its commit. Clearing it (an empty post, once
    // the core's thread has ended and while the stream's receiver is still alive) commits what is queued and
    // hands it over on the caller's thread.
    using Post = std::function<void(std::function<void()>)>;
    void set_executor(Post post);
    // The results committed since the last call: their units, stream messages and meals (each meal once). Runs
    // on the core's thread when posted by the store's wake; tests call it after Store::flush().
    void take_results();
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
    api::json pause_pond(const std::string& pond, const api::json& body, const api::Principal& who) override;
    api::json pause_farm(const api::json& body, const api::Principal& who) override;
    api::json resume_farm(const api::Principal& who) override;
    api::json post_sampling(const std::string& pond, const api::json& body, const api::Principal& who) override;
    api::json list_zones(const std::optional<std::string>& pond) const override;
    api::json get_zone(const std::string& zone) const override;
    api::json set_zone_override(const std::string& zone, const api::json& body, const api::Principal& who) override;
    api::json clear_zone_override(const std::string& zone, const api::Principal& who) override;
    api::json list_dispensers() const override;
    Serialised list_dispensers_serialised() const override;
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
               const std::string& summary, const std::string& address) override;
    api::json list_commissioning_jobs(const api::ListQuery& q) const override;
    api::json get_commissioning_job(std::int64_t id) const override;
    api::json commissioning_report(std::int64_t id) const override;
    api::json create_commissioning_job(const api::json& body, const api::Principal& who) override;
    api::json commissioning_action(std::int64_t id, const api::json& body, const api::Principal& who) override;
    api::json report_feed(const api::ListQuery& q, const std::string& group) const override;
    api::json report_fcr(const std::optional<std::string>& pond) const override;
    std::string export_doses_csv(const api::ListQuery& q) const override;
    api::json list_webhooks() const override;
    api::json get_webhook(const std::string& id) const override;
    api::json create_webhook(const api::json& body, const api::Principal& who) override;
    api::json patch_webhook(const std::string& id, const api::json& merge_patch, const api::Principal& who) override;
    void remove_webhook(const std::string& id, const api::Principal& who) override;
    api::json test_webhook(const std::string& id, const api::Principal& who) override;
    api::json list_webhook_deliveries(const std::string& id, const api::ListQuery& q) const override;
    api::json upload_firmware(const std::string& bytes, const api::Principal& who) override;
    api::json list_firmware() const override;
    api::json create_rollout(const api::json& body, const api::Principal& who) override;
    api::json list_rollouts() const override;
    api::json get_rollout(std::int64_t id) const override;
    api::json cancel_rollout(std::int64_t id, const api::Principal& who) override;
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
    // finish_meal=false: the caller finishes the doses' meals itself, each once (take_results).
    void dose_ended(const DoseDispatcher::Completed& c, Outbox& out, bool finish_meal = true);
    // Stream messages out, and event changes to the webhooks; call with no lock held.
    void emit(Outbox& out);
    // The config's webhook endpoints the store does not have yet (API edits stay, as with users).
    void seed_webhooks();
    // A pause's end: RFC 3339 with an offset, or farm-local "YYYY-MM-DDTHH:MM[:SS]"; 400 when bad or past.
    TimeMs pause_until_ms(const api::json& body) const;
    // Ponds whose timed pause ended: resumed, with an event, an audit row and their stream message.
    void resume_due(Outbox& out);
    // Views with the current state of the other components.
    api::json pond_view(const farm::Farm& farm, const farm::Pond& p) const;
    api::json zone_view(const farm::Farm& farm, const farm::Pond& p, const farm::Zone& z) const;
    api::json dispenser_view(const farm::Dispenser& d) const;
    // A commissioning job's dose: made like a manual one (history, exactly once), waited for.
    commission::DoseOutcomeOnLink commissioning_dose(const std::string& dispenser, double target_g, ControllerKind k,
                                                     double timeout_s, const std::function<void()>& meanwhile,
                                                     const std::string& by);

    // GET /dispensers kept serialised (issue 16): each dispenser's JSON is redone only when its unit or the farm
    // changed, by one caller at a time; the others meanwhile answer with the list as last built (at most one
    // rebuild behind the units, never behind an edit of the farm). No lock is held to read the kept answer.
    struct DispenserList {
        std::shared_ptr<const farm::Farm> farm;  // the model the bytes are of
        std::uint64_t unit_changes = 0;          // LiveUnits::changes() they include
        Serialised answer;
    };
    std::shared_ptr<const DispenserList> build_dispenser_list(const std::shared_ptr<const farm::Farm>& farm) const;
    mutable std::mutex list_mu_;                                 // one rebuild at a time; guards the two below
    mutable std::map<std::string, std::string> list_fragments_;  // by dispenser id: its JSON text
    mutable std::uint64_t list_generation_ = 0;
    mutable std::shared_ptr<const DispenserList> list_;           // std::atomic_load / atomic_store only
    const std::string list_nonce_ = std::to_string(system_ms());  // ETags of another run never match

    CoreOptions options_;
    std::unique_ptr<store::Store> store_;
    std::unique_ptr<FarmEditor> editor_;
    LiveUnits units_;
    DoseDispatcher dispatcher_;
    std::unique_ptr<MealScheduler> scheduler_;
    Stream stream_;
    void tell_lines();
    std::int64_t last_beat_steady_ms_ = 0, last_holds_steady_ms_ = 0;
    std::map<std::string, std::optional<std::pair<bool, std::string>>> holds_told_;
    std::unique_ptr<WebhookSender> webhooks_;  // its own thread; before commissioning_: jobs raise events
    DoseLink* link_ = nullptr;  // set before start(); its register port is the commissioning's way to a unit
    std::unique_ptr<Commissioning> commissioning_;  // its job threads use the components above
    // Why a pond may not lose a unit for window_ms of farm time (a meal running or due), for the roll-out.
    std::optional<std::string> meal_conflict(const std::string& pond, std::int64_t window_ms) const;
    std::unique_ptr<FirmwareRollouts> firmware_;  // last: its thread uses the components above
};

}  // namespace feeder::service
