// Internal: the route table (one row per method + path: permission, query, body, handler) shared by api.cpp.
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "feeder/api/api.hpp"

namespace feeder::api::detail {

enum class ParamKind { kLimit, kCursor, kText, kDate, kDateOrTime, kBool, kEnum };

struct Param {
    std::string name;
    ParamKind kind;
    std::vector<std::string> values{};  // kEnum only
    bool required = false;
};

// kOctets: the raw bytes of an application/octet-stream body (Ctx::req.body), handed over unparsed.
enum class Body { kNone, kOptional, kRequired, kOctets };

// A bad path or query parameter: problem+json with errors[{parameter, detail}].
struct ParamError {
    std::string parameter;
    std::string detail;
};

struct Ctx {
    Service& service;
    const Request& req;
    const Principal& who;
    std::map<std::string, std::string> params;  // decoded path parameters
    std::map<std::string, std::string> args;    // validated query parameters
    ListQuery list;                             // the same, as the service wants them
    json body = json::object();                 // {} when the route takes none or none was sent

    const std::string& param(const std::string& name) const { return params.at(name); }
    std::optional<std::string> arg(const std::string& name) const {
        auto it = args.find(name);
        return it == args.end() ? std::nullopt : std::optional<std::string>(it->second);
    }
};

using Handler = std::function<Response(Ctx&)>;

struct Route {
    std::string method;
    std::string path;
    Permission permission;
    std::vector<Param> query;
    Body body;
    Handler handler;
    std::vector<std::string> segments{};  // path split at '/', filled by route_table()
};

const std::vector<Route>& route_table();

Response json_response(int status, const json& body);

}  // namespace feeder::api::detail
