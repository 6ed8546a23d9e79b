// Role names of the service port (service.hpp declares them; the API owns the header, so it defines them).
#include "feeder/api/service.hpp"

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

std::optional<Role> role_from_string(const std::string& s) {
    for (Role r : {Role::kViewer, Role::kOperator, Role::kAdmin, Role::kIntegration})
        if (s == to_string(r)) return r;
    return std::nullopt;
}

}  // namespace feeder::api
