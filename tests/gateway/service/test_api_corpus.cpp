// fuzz_api_http's corpus (seeds and finding reproducers) replayed through the Api over the real core: no 5xx.
//
// The fuzzer runs the API over the tests' FakeService, which accepts whatever passed the schema; the core's own
// reading of each body (every POST/PUT/PATCH route has a seed) is not compiled into it (SQLite, the planner and
// commissioning with Ceres, under clang and sanitizers). This replay covers that side for the inputs kept in the tree:
// each file, in name order on one core (as one client's session would; deletes are named z_* to come last), must
// answer below 500 (503 aside, below). The seeds use the example farm's ids so they reach past the core's lookups;
// the fake's tokens are swapped for real users' tokens.
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <string>
#include <vector>

#include "../../fuzz/api_input.hpp"
#include "feeder/api/api.hpp"
#include "feeder/service/core.hpp"
#include "service_fixture.hpp"

namespace feeder::service {
namespace {

using api::json;
using namespace feeder::service::testing;

std::string replace_all(std::string s, const std::string& from, const std::string& to) {
    for (std::size_t at = 0; (at = s.find(from, at)) != std::string::npos; at += to.size())
        s.replace(at, from.size(), to);
    return s;
}

TEST(ApiCorpusOnTheCore, NoSeedOrReproducerGetsA5xx) {
    FarmDir farm;
    FarmClock clock = FarmClock::manual(local("2026-12-14T05:50"));
    FakeLink link;
    auto core = core_on(farm, clock, link);
    for (const char* bus : {"line-a", "line-b"})
        for (int u = 1; u <= 3; ++u) core->on_unit_state(ready_unit(bus, u));

    // The fake's four tokens, as users of the core.
    const api::Principal root{"root", api::Role::kAdmin};
    std::map<std::string, std::string> tokens;
    for (const char* role : {"viewer", "operator", "admin", "integration"})
        tokens[std::string(role) + "-token"] =
            core->create_user({{"name", std::string("fz-") + role}, {"role", role}}, root)
                .at("token")
                .get<std::string>();

    api::ApiOptions o;
    o.rate_per_s = 0;  // the replay is a burst; the limiter has its own tests
    api::Api api(*core, o);

    const fs::path dir = fs::path(FEEDER_SOURCE_DIR) / "tests/fuzz/corpus/fuzz_api_http";
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(dir))
        if (e.is_regular_file()) files.push_back(e.path());
    std::sort(files.begin(), files.end());
    ASSERT_GE(files.size(), 40u) << "the corpus is in " << dir;

    int replayed = 0;
    for (const fs::path& f : files) {
        std::ifstream in(f, std::ios::binary);
        std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        for (const auto& [fake, real] : tokens) text = replace_all(text, fake, real);
        const api::Request req = api::fuzz::parse_request(text);
        std::string upgrade = req.header("Upgrade");
        std::transform(upgrade.begin(), upgrade.end(), upgrade.begin(),
                       [](unsigned char c) { return std::tolower(c); });
        if (upgrade.find("websocket") != std::string::npos) continue;  // Api::admit_stream's, not Api::handle's
        // Health is the gateway's state (no DDS here: degraded, 503), not an answer to the input.
        if (req.path == "/healthz" || req.path == "/api/v1/healthz") continue;
        const api::Response res = api.handle(req);
        // 503 is the core saying a part is missing here (commissioning needs the bridges' register tunnel, which this
        // core has not): the gateway's state again. A 500, or any other 5xx, is a finding.
        const bool unavailable =
            res.status == 503 && res.body.find("urn:feeder:problem:unavailable") != std::string::npos;
        if (!unavailable)
            EXPECT_LT(res.status, 500) << f.filename() << ": " << req.method << " " << req.target << " -> "
                                       << res.body.substr(0, 400);
        ++replayed;
    }
    EXPECT_GE(replayed, 40);
}

}  // namespace
}  // namespace feeder::service
