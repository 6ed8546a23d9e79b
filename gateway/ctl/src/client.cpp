// ApiClient: /api/v1 targets, bearer token, JSON decoding and list paging over a Transport.
#include "feeder/ctl/client.hpp"

#include <algorithm>
#include <set>

namespace feeder::ctl {

HttpResult ApiClient::call(const std::string& method, const std::string& target, const std::string& body,
                           const std::string& accept) const {
    Headers headers{{"Accept", accept}};
    if (!options_.token.empty()) headers.emplace_back("Authorization", "Bearer " + options_.token);
    if (!body.empty()) headers.emplace_back("Content-Type", "application/json");
    HttpResult r = transport_(options_.endpoint, method, options_.endpoint.base_path + kApiPrefix + target, body,
                              headers, options_.timeout);
    if (r.status < 200 || r.status >= 300) throw HttpFailure(std::move(r));
    return r;
}

json ApiClient::parse(const HttpResult& r, const std::string& target) const {
    if (r.status == 204 || r.body.empty()) return json::object();
    json j = json::parse(r.body, nullptr, /*allow_exceptions=*/false);
    if (j.is_discarded())
        throw BadAnswer("the answer to " + target + " is not JSON (HTTP " + std::to_string(r.status) +
                        ", Content-Type '" + r.content_type + "') — is --url the gateway?");
    return j;
}

json ApiClient::get(const Target& target) const { return parse(call("GET", target.str()), target.str()); }

json ApiClient::post(const std::string& path, const json& body) const {
    return parse(call("POST", path, body.dump()), path);
}

json ApiClient::post(const std::string& path) const { return parse(call("POST", path), path); }

json ApiClient::list(const Target& filters, std::size_t max_items, std::size_t page_max) const {
    json items = json::array();
    std::string cursor;
    std::set<std::string> seen;  // a server handing back a cursor twice would page forever
    while (items.size() < max_items) {
        Target t = filters;
        if (page_max > 0) t.param("limit", std::to_string(std::min(page_max, max_items - items.size())));
        if (!cursor.empty()) t.param("cursor", cursor);
        const json page = get(t);
        const json* rows = nullptr;
        if (page.is_array())
            rows = &page;
        else if (page.is_object() && page.contains("items") && page["items"].is_array())
            rows = &page["items"];
        else
            throw BadAnswer("the answer to " + t.str() + " is not a list ({items, next_cursor})");
        for (const auto& row : *rows) {
            if (items.size() >= max_items) break;
            items.push_back(row);
        }
        if (!page.is_object() || !page.contains("next_cursor") || !page["next_cursor"].is_string()) break;
        cursor = page["next_cursor"].get<std::string>();
        if (cursor.empty() || rows->empty() || !seen.insert(cursor).second) break;
    }
    return items;
}

}  // namespace feeder::ctl
