// Role names of the service port and its default serialised answers (service.hpp declares them; the API owns the
// header, so it defines them).
#include "feeder/api/service.hpp"

#include <cstdio>
#include <functional>

namespace feeder::api {

const char* to_string(Role r) {
    switch (r) {
        case Role::kViewer: return "viewer";
        case Role::kOperator: return "operator";
        case Role::kAdmin: return "admin";
        case Role::kIntegration: return "integration";
    }
    return "viewer";
}

Service::Serialised Service::list_dispensers_serialised() const {
    auto body =
        std::make_shared<const std::string>(list_dispensers().dump(-1, ' ', false, json::error_handler_t::replace));
    char tag[32];
    std::snprintf(tag, sizeof tag, "\"%016zx\"", std::hash<std::string>{}(*body));
    return {std::move(body), tag};
}

namespace {
[[noreturn]] void no_updater() { throw ApiError(501, "Not implemented", "this gateway has no firmware updater"); }
}  // namespace
json Service::upload_firmware(const std::string&, const Principal&) { no_updater(); }
json Service::list_firmware() const { no_updater(); }
json Service::create_rollout(const json&, const Principal&) { no_updater(); }
json Service::list_rollouts() const { no_updater(); }
json Service::get_rollout(std::int64_t) const { no_updater(); }
json Service::cancel_rollout(std::int64_t, const Principal&) { no_updater(); }

std::optional<Role> role_from_string(const std::string& s) {
    for (Role r : {Role::kViewer, Role::kOperator, Role::kAdmin, Role::kIntegration})
        if (s == to_string(r)) return r;
    return std::nullopt;
}

}  // namespace feeder::api
