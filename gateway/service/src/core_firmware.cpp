// The gateway core's firmware updates (issue 18): the API's calls handed to FirmwareRollouts, and the meal window it asks.
#include "api_support.hpp"
#include "feeder/service/core.hpp"

namespace feeder::service {

using api::json;

api::json GatewayCore::upload_firmware(const std::string& bytes, const api::Principal& who) {
    return firmware_->upload(bytes, who.user);
}
api::json GatewayCore::list_firmware() const { return firmware_->list_images(); }
api::json GatewayCore::create_rollout(const api::json& body, const api::Principal& who) {
    return firmware_->create(body, who.user);
}
api::json GatewayCore::list_rollouts() const { return firmware_->list(); }
api::json GatewayCore::get_rollout(std::int64_t id) const { return firmware_->get(id); }
api::json GatewayCore::cancel_rollout(std::int64_t id, const api::Principal& who) {
    return firmware_->cancel(id, who.user);
}

// A meal of the pond running (the store's meal runs: pending ones handed to the line and due, running ones), or one
// due within the window: the unit would be in the bootloader when its dose comes.
std::optional<std::string> GatewayCore::meal_conflict(const std::string& pond, std::int64_t window_ms) const {
    const auto s = editor_->snapshot();
    const TimeMs now = options_.clock.now_ms();
    store::MealFilter mf;
    mf.pond = pond;
    for (auto st : {store::MealStatus::kRunning, store::MealStatus::kPending}) {
        mf.status = st;
        for (const auto& m : store_->list_meal_runs(mf, 50).items)
            if (m.status == store::MealStatus::kRunning || m.scheduled_at_ms <= now + window_ms)
                return "meal " + m.meal + " of pond " + pond + " is " +
                       (m.status == store::MealStatus::kRunning ? "running" : "due at " + m.local_time);
    }
    std::vector<MealTime> meals;
    for (const auto& p : s.farm->ponds)
        if (p.id == pond)
            for (const auto& m : p.meals) meals.push_back(MealTime{p.id, m.id, m.time.minutes});
    const auto due = s.calendar->occurrences(meals, now, now + window_ms);
    if (!due.empty())
        return "meal " + due.front().meal + " of pond " + pond + " is due at " +
               format_hh_mm(due.front().minute_of_day) + ", before the transfer would end (" +
               std::to_string(window_ms / 60000) + " farm minutes)";
    return std::nullopt;
}

}  // namespace feeder::service
