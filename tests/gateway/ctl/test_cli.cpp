// feederctl end to end on a fake transport: arguments -> requests, output, exit codes.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <sys/stat.h>
#include <unistd.h>

#include "fake_gateway.hpp"
#include "feeder/ctl/problem.hpp"

using namespace feeder::ctl;
using namespace feeder::ctl::test;

namespace {

json dose_json(int id, const std::string& status, json delivered = nullptr) {
    return {{"id", id},
            {"pond", "p1"},
            {"zone", "z1"},
            {"dispenser", "d1"},
            {"meal", nullptr},
            {"target_g", 120},
            {"delivered_g", delivered},
            {"error_g", nullptr},
            {"controller", "p"},
            {"status", status},
            {"fault", nullptr}};
}

std::string header(const Call& c, const std::string& name) { return header_value(c.headers, name); }

}  // namespace

// ---- global options -----------------------------------------------------------------------------

TEST(CtlCli, DefaultsUrlFromEnvironmentTokenAndTimeout) {
    Runner r;
    r.env["FEEDER_URL"] = "http://10.0.0.5:9000/feeder";
    r.env["FEEDER_TOKEN"] = "envtok";
    r.gateway.answers = {answer({{"status", "ok"}, {"checks", json::object()}})};
    EXPECT_EQ(r.run({"health"}), 0) << r.err;
    ASSERT_EQ(r.gateway.calls.size(), 1u);
    EXPECT_EQ(r.call().endpoint.host, "10.0.0.5");
    EXPECT_EQ(r.call().endpoint.port, "9000");
    EXPECT_EQ(r.call().method, "GET");
    EXPECT_EQ(r.call().target, "/feeder/api/v1/healthz");
    EXPECT_EQ(header(r.call(), "Authorization"), "Bearer envtok");
    EXPECT_EQ(header(r.call(), "Accept"), "application/json");
    EXPECT_EQ(r.call().timeout, std::chrono::milliseconds(10000));
}

TEST(CtlCli, OptionsBeatEnvironmentAndWorkAfterTheSubcommand) {
    Runner r;
    r.env["FEEDER_URL"] = "http://10.0.0.5:9000";
    r.env["FEEDER_TOKEN"] = "envtok";
    r.gateway.answers = {answer({{"status", "ok"}})};
    EXPECT_EQ(r.run({"health", "--url", "http://127.0.0.1:8181", "--token", "cli", "--timeout", "2.5"}), 0) << r.err;
    EXPECT_EQ(r.call().endpoint.port, "8181");
    EXPECT_EQ(header(r.call(), "Authorization"), "Bearer cli");
    EXPECT_EQ(r.call().timeout, std::chrono::milliseconds(2500));
    // an alias's --url and one more on the line: the last one counts
    r.gateway.answers = {answer({{"status", "ok"}})};
    EXPECT_EQ(r.run({"--url", "http://10.0.0.1:1", "health", "--url", "http://10.0.0.2:2"}), 0) << r.err;
    EXPECT_EQ(r.call(1).endpoint.host, "10.0.0.2");
}

TEST(CtlCli, NoTokenMeansNoAuthorizationHeaderAndA401SaysHow) {
    Runner r;
    r.gateway.answers = {problem(401, "Unauthorized", "a bearer token is required")};
    EXPECT_EQ(r.run({"events"}), 2);
    EXPECT_EQ(header(r.call(), "Authorization"), "");
    EXPECT_EQ(r.call().endpoint.authority(), "127.0.0.1:8080");  // the documented default
    EXPECT_NE(r.err.find("feederctl: Unauthorized: a bearer token is required\n"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("--token-file"), std::string::npos) << r.err;
}

TEST(CtlCli, TokenFileIsUsedAndAReadableOneRefused) {
    const std::string path = "/tmp/feederctl-test-token-" + std::to_string(::getpid());
    std::ofstream(path) << "filetok\n";
    ::chmod(path.c_str(), 0600);
    Runner r;
    r.gateway.answers = {answer({{"status", "ok"}})};
    EXPECT_EQ(r.run({"--token-file", path, "health"}), 0) << r.err;
    EXPECT_EQ(header(r.call(), "Authorization"), "Bearer filetok");

    ::chmod(path.c_str(), 0644);
    Runner r2;
    EXPECT_EQ(r2.run({"--token-file", path, "health"}), 1);
    EXPECT_TRUE(r2.gateway.calls.empty());  // nothing is sent with a token that may have leaked
    EXPECT_NE(r2.err.find("chmod 600 " + path), std::string::npos) << r2.err;
    std::filesystem::remove(path);

    Runner r3;
    EXPECT_EQ(r3.run({"--token", "a", "--token-file", path, "health"}), 1);  // one or the other
}

TEST(CtlCli, UsageErrorsExitOneAndSendNothing) {
    const std::vector<std::vector<std::string>> bad = {
        {},
        {"frobnicate"},
        {"dose", "--dispenser", "d1"},
        {"dose", "--dispenser", "d1", "--grams", "0"},
        {"dose", "--dispenser", "d1", "--grams", "nan"},
        {"dose", "--dispenser", "d1", "--grams", "5", "--controller", "pid"},
        {"plan", "--pond", "p1", "--date", "01/03/2026"},
        {"history", "--limit", "0"},
        {"history", "--from", "yesterday"},
        {"history", "--to", "2026-03-01 06:00:00Z"},  // the gateway takes only a 'T'
        {"history", "--limit", "10", "--dispenser", ""},
        {"history", "--status", "weird"},
        {"export", "--from", "2026-03-01"},
        {"observe", "--pond", "p1", "--kind", "salinity", "--value", "3"},
        {"ack", "x"},
        {"--url", "https://gw.farm", "status"},
        {"--timeout", "-1", "status"},
        {"--token", "two words", "status"},
    };
    for (const auto& args : bad) {
        Runner r;
        EXPECT_EQ(r.run(args), 1) << ::testing::PrintToString(args) << r.err;
        EXPECT_TRUE(r.gateway.calls.empty()) << ::testing::PrintToString(args);
        EXPECT_EQ(r.err.rfind("feederctl: ", 0), 0u) << r.err;
    }
}

TEST(CtlCli, HelpExitsZeroAndSaysTlsIsTheProxysJob) {
    Runner r;
    EXPECT_EQ(r.run({"--help"}), 0);
    EXPECT_NE(r.out.find("reverse proxy"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("Exit codes"), std::string::npos) << r.out;
}

// ---- status ---------------------------------------------------------------------------------

TEST(CtlCli, StatusReadsFarmPondsAndDispensers) {
    Runner r;
    r.gateway.answers = {
        answer({{"name", "Farm A"}, {"timezone", "UTC"}}),
        answer({{"items", json::array({{{"id", "p1"}, {"name", "N"}, {"paused", true}}})}, {"next_cursor", nullptr}}),
        answer(json::array(
            {{{"id", "d1"}, {"pond", "p1"}, {"zone", "z1"}, {"state", {{"online", true}, {"hopper_g", 500}}}}})),
    };
    EXPECT_EQ(r.run({"status"}), 0) << r.err;
    ASSERT_EQ(r.gateway.calls.size(), 3u);
    EXPECT_EQ(r.call(0).target, "/api/v1/farm");
    EXPECT_EQ(r.call(1).target, "/api/v1/ponds");
    EXPECT_EQ(r.call(2).target, "/api/v1/dispensers");
    EXPECT_NE(r.out.find("farm: Farm A (UTC)"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("p1    N     yes"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("500.0"), std::string::npos) << r.out;
}

TEST(CtlCli, StatusJsonIsOneDocument) {
    Runner r;
    r.gateway.answers = {answer({{"name", "F"}}), answer(json::array()), answer(json::array())};
    EXPECT_EQ(r.run({"--json", "status"}), 0) << r.err;
    const json j = json::parse(r.out);
    EXPECT_EQ(j["farm"]["name"], "F");
    EXPECT_TRUE(j["ponds"].is_array());
    EXPECT_TRUE(j["dispensers"].is_array());
}

// ---- dose -------------------------------------------------------------------------------------

TEST(CtlCli, DosePostsTheBodyAndPrintsTheDose) {
    Runner r;
    r.gateway.answers = {answer(dose_json(42, "pending"), 201)};
    EXPECT_EQ(r.run({"--token", "t", "dose", "--dispenser", "d1", "--grams", "120", "--controller", "fuzzy",
                     "--request-id", "job-7"}),
              0)
        << r.err;
    ASSERT_EQ(r.gateway.calls.size(), 1u);
    EXPECT_EQ(r.call().method, "POST");
    EXPECT_EQ(r.call().target, "/api/v1/doses");
    EXPECT_EQ(header(r.call(), "Content-Type"), "application/json");
    EXPECT_EQ(r.call().body_json(),
              json({{"dispenser", "d1"}, {"target_g", 120.0}, {"controller", "fuzzy"}, {"request_id", "job-7"}}));
    EXPECT_EQ(r.out, "dose 42: dispenser d1 (pond p1, zone z1), target 120.0 g, controller p, pending\n");
}

TEST(CtlCli, DoseWithoutRequestIdSendsAFreshUuidEachTime) {
    Runner r;
    r.gateway.handler = [](const Call&) { return answer(dose_json(1, "pending"), 201); };
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "5"}), 0);
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "5"}), 0);
    const std::string a = r.call(0).body_json()["request_id"], b = r.call(1).body_json()["request_id"];
    EXPECT_EQ(a.size(), 36u);
    EXPECT_EQ(a[14], '4');  // version 4
    EXPECT_NE(a, b);
    EXPECT_FALSE(r.call(0).body_json().contains("controller"));  // the dispenser's own controller
}

TEST(CtlCli, DoseRepeatedRequestIdSaysSo) {
    Runner r;
    // 200 instead of 201: the dose made the first time with this request_id
    r.gateway.answers = {answer(dose_json(42, "delivered", 119.9), 200),
                         // the core's {dose, created} shape is read as well
                         answer({{"dose", dose_json(43, "pending")}, {"created", false}}, 201)};
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "120", "--request-id", "job-7"}), 0);
    EXPECT_EQ(r.out.rfind("request id job-7 was used before; dose 42", 0), 0u) << r.out;
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "120", "--request-id", "job-8"}), 0);
    EXPECT_EQ(r.out.rfind("request id job-8 was used before; dose 43", 0), 0u) << r.out;
    Runner r2;
    EXPECT_EQ(r2.run({"dose", "--dispenser", "d1", "--grams", "1", "--request-id", std::string(129, 'x')}), 1);
}

TEST(CtlCli, DoseJsonPrintsTheDose) {
    Runner r;
    r.gateway.answers = {answer(dose_json(42, "pending"), 201)};
    EXPECT_EQ(r.run({"--json", "dose", "--dispenser", "d1", "--grams", "120"}), 0);
    EXPECT_EQ(json::parse(r.out), dose_json(42, "pending"));
}

TEST(CtlCli, DoseRefusedPrintsTheProblemWithPointers) {
    Runner r;
    r.gateway.answers = {problem(400, "Invalid request", "target_g is out of range",
                                 json::array({{{"pointer", "/target_g"}, {"detail", "must be at most 2000"}}}))};
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "5000"}), 2);
    EXPECT_EQ(r.err, "feederctl: Invalid request: target_g is out of range\n  /target_g: must be at most 2000\n");
    EXPECT_EQ(r.out, "");
}

TEST(CtlCli, DoseWaitPollsUntilDeliveredAndShowsProgress) {
    Runner r;
    r.gateway.answers = {
        answer(dose_json(42, "pending"), 201),
        answer(dose_json(42, "running")),
        answer({{"id", "d1"}, {"state", {{"dose_id", 42}, {"progress_pct", 50}}}}),
        answer(dose_json(42, "running")),
        answer({{"id", "d1"}, {"state", {{"dose_id", 42}, {"progress_pct", 90}}}}),
        answer(dose_json(42, "delivered", 119.8)),
    };
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "120", "--wait", "--poll", "0.2"}), 0) << r.err;
    ASSERT_EQ(r.gateway.calls.size(), 6u);
    EXPECT_EQ(r.call(1).target, "/api/v1/doses/42");
    EXPECT_EQ(r.call(2).target, "/api/v1/dispensers/d1");
    EXPECT_EQ(r.sleeps.size(), 3u);
    EXPECT_EQ(r.sleeps[0], std::chrono::milliseconds(200));
    EXPECT_EQ(r.err,
              "dose 42: pending\ndose 42: running 50% of 120.0 g\ndose 42: running 90% of 120.0 g\n"
              "dose 42: delivered, 119.8 of 120.0 g\n");
    EXPECT_NE(r.out.find("delivered 119.8 g"), std::string::npos) << r.out;
}

TEST(CtlCli, DoseWaitExitsFiveWhenNotDelivered) {
    Runner r;
    json aborted = dose_json(42, "aborted", 30.5);
    aborted["fault"] = "jam";
    r.gateway.answers = {answer(dose_json(42, "sent"), 201), answer(aborted)};
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "120", "--wait"}), 5);
    EXPECT_NE(r.err.find("feederctl: dose 42 was not delivered: aborted (jam)"), std::string::npos) << r.err;
}

TEST(CtlCli, DoseWaitRidesOutABriefOutageButNotALongOne) {
    Runner r;
    int polls = 0;
    r.gateway.handler = [&](const Call& c) -> HttpResult {
        if (c.method == "POST") return answer(dose_json(42, "running"), 201);
        if (c.target.find("/dispensers/") != std::string::npos) return problem(503, "Unavailable", "x");
        ++polls;
        if (polls == 1) throw ConnectionError("cannot connect to 127.0.0.1:8080: Connection refused", false);
        if (polls == 2) return answer(dose_json(42, "running"));
        throw ConnectionError("cannot connect to 127.0.0.1:8080: Connection refused", false);
    };
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "120", "--wait"}), 4);
    EXPECT_EQ(polls, 5);  // 1 failure, 1 answer, then 3 failures in a row
    EXPECT_NE(r.err.find("trying again"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("dose 42 was made and goes on"), std::string::npos) << r.err;
}

TEST(CtlCli, DoseWaitGivesUpAfterTheWaitTimeout) {
    Runner r;
    r.gateway.handler = [](const Call& c) {
        return c.method == "POST" ? answer(dose_json(42, "pending"), 201) : answer(dose_json(42, "pending"));
    };
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "120", "--wait", "--poll", "2", "--wait-timeout", "10"}),
              5);
    EXPECT_EQ(r.sleeps.size(), 5u);  // 5 polls of 2 s
    EXPECT_NE(r.err.find("did not end within 10 s (--wait-timeout)"), std::string::npos) << r.err;
}

TEST(CtlCli, DoseWaitBacksOffWhenRateLimited) {
    Runner r;
    HttpResult limited = problem(429, "Too many requests", "slow down");
    limited.headers.emplace_back("Retry-After", "7");
    r.gateway.answers = {answer(dose_json(42, "pending"), 201), limited, answer(dose_json(42, "delivered", 120))};
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "120", "--wait"}), 0) << r.err;
    ASSERT_EQ(r.sleeps.size(), 3u);
    EXPECT_EQ(r.sleeps[1], std::chrono::milliseconds(7000));
}

TEST(CtlCli, LostAnswerToADoseNamesTheRequestIdToRepeatWith) {
    Runner r;
    r.gateway.handler = [](const Call&) -> HttpResult {
        throw ConnectionError("no answer from 127.0.0.1:8080 within 10 s (--timeout); the request was sent", true);
    };
    EXPECT_EQ(r.run({"dose", "--dispenser", "d1", "--grams", "120", "--request-id", "r-9"}), 4);
    EXPECT_NE(r.err.find("repeat with --request-id r-9"), std::string::npos) << r.err;
}

// ---- plans, meals, history ----------------------------------------------------------------------

TEST(CtlCli, PlanAndMealsQueries) {
    Runner r;
    r.now = 1797117600;  // 2026-12-12T23:20:00Z: already the 13th in Ho Chi Minh City (UTC+7)
    r.gateway.answers = {answer({{"pond", "p 1"}, {"date", "2026-03-01"}, {"meals", json::array()}}),
                         answer({{"name", "F"}, {"timezone", "Asia/Ho_Chi_Minh"}}), answer({{"pond", "p1"}}),
                         answer({{"items", json::array()}, {"next_cursor", nullptr}})};
    EXPECT_EQ(r.run({"plan", "--pond", "p 1", "--date", "2026-03-01"}), 0) << r.err;
    EXPECT_EQ(r.call(0).target, "/api/v1/plans?pond=p%201&date=2026-03-01");
    // the API requires a date: without --date, today in the farm's zone, not in the operator's
    EXPECT_EQ(r.run({"plan", "--pond", "p1"}), 0) << r.err;
    EXPECT_EQ(r.call(1).target, "/api/v1/farm");
    EXPECT_EQ(r.call(2).target, "/api/v1/plans?pond=p1&date=2026-12-13");
    EXPECT_EQ(r.run({"meals", "--pond", "p1", "--date", "2026-03-02"}), 0);
    EXPECT_EQ(r.call(3).target, "/api/v1/meals?date=2026-03-02&pond=p1&limit=500");
    EXPECT_EQ(r.out, "no meals\n");

    Runner r2;
    r2.gateway.answers = {answer({{"name", "F"}, {"timezone", "Mars/Olympus_Mons"}})};
    EXPECT_EQ(r2.run({"plan", "--pond", "p1"}), 1);
    EXPECT_NE(r2.err.find("give --date"), std::string::npos) << r2.err;
}

TEST(CtlCli, HistoryFollowsCursorsUntilTheLimit) {
    Runner r;
    auto page = [](int first, int n, json cursor) {
        json items = json::array();
        for (int i = 0; i < n; ++i) items.push_back(dose_json(first + i, "delivered", 120));
        return answer({{"items", items}, {"next_cursor", cursor}});
    };
    r.gateway.answers = {page(1, 2, "c2"), page(3, 2, "c3"), page(5, 1, "c4")};
    EXPECT_EQ(r.run({"history", "--pond", "p1", "--status", "delivered", "--from", "2026-03-01", "--to",
                     "2026-03-02T00:00:00Z", "--limit", "5"}),
              0)
        << r.err;
    ASSERT_EQ(r.gateway.calls.size(), 3u);
    EXPECT_EQ(r.call(0).target,
              "/api/v1/doses?pond=p1&status=delivered&from=2026-03-01&to=2026-03-02T00%3A00%3A00Z&limit=5");
    EXPECT_EQ(r.call(1).target,
              "/api/v1/doses?pond=p1&status=delivered&from=2026-03-01&to=2026-03-02T00%3A00%3A00Z&limit=3&cursor=c2");
    EXPECT_EQ(r.call(2).target,
              "/api/v1/doses?pond=p1&status=delivered&from=2026-03-01&to=2026-03-02T00%3A00%3A00Z&limit=1&cursor=c3");
    // header + 5 rows, although the last page had a next cursor
    EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 6) << r.out;
}

TEST(CtlCli, HistoryStopsAtTheEndOrARepeatedCursor) {
    Runner r;
    r.gateway.answers = {answer({{"items", json::array({dose_json(1, "lost")})}, {"next_cursor", "same"}}),
                         answer({{"items", json::array({dose_json(2, "lost")})}, {"next_cursor", "same"}})};
    EXPECT_EQ(r.run({"--json", "history"}), 0) << r.err;
    EXPECT_EQ(r.gateway.calls.size(), 2u);  // not forever
    EXPECT_EQ(json::parse(r.out).size(), 2u);
    EXPECT_EQ(r.call(0).target, "/api/v1/doses?limit=50");
}

TEST(CtlCli, ListThatIsNotAListIsAnUnreadableAnswer) {
    Runner r;
    r.gateway.answers = {answer({{"unexpected", true}})};
    EXPECT_EQ(r.run({"history"}), 3);
    Runner r2;
    r2.gateway.answers = {HttpResult{200, "text/html", "<html>router login</html>", {}}};
    EXPECT_EQ(r2.run({"health"}), 3);
    EXPECT_NE(r2.err.find("not JSON"), std::string::npos) << r2.err;
}

// ---- export -----------------------------------------------------------------------------------

TEST(CtlCli, ExportToStdoutAndAtomicallyToAFile) {
    const std::string csv = "id,pond,target_g\n1,p1,120.0\n2,p1,80.0\n";
    Runner r;
    r.gateway.handler = [&](const Call&) { return HttpResult{200, "text/csv", csv, {}}; };
    EXPECT_EQ(r.run({"export", "--from", "2026-03-01", "--to", "2026-03-31", "--pond", "p1"}), 0) << r.err;
    EXPECT_EQ(r.call().target, "/api/v1/export/doses.csv?from=2026-03-01&to=2026-03-31&pond=p1");
    EXPECT_EQ(header(r.call(), "Accept"), "text/csv");
    EXPECT_EQ(r.out, csv);

    const std::string path = "/tmp/feederctl-test-export-" + std::to_string(::getpid()) + ".csv";
    std::ofstream(path) << "previous";
    EXPECT_EQ(r.run({"export", "--from", "2026-03-01", "--to", "2026-03-31", "-o", path}), 0) << r.err;
    std::ifstream f(path);
    EXPECT_EQ(std::string(std::istreambuf_iterator<char>(f), {}), csv);
    EXPECT_EQ(r.out, "");
    EXPECT_NE(r.err.find("wrote 2 doses to " + path), std::string::npos) << r.err;

    // a refused export leaves the old file as it was
    r.gateway.handler = [](const Call&) { return problem(400, "Invalid request", "from after to"); };
    EXPECT_EQ(r.run({"export", "--from", "2026-04-01", "--to", "2026-03-01", "-o", path}), 2);
    std::ifstream g(path);
    EXPECT_EQ(std::string(std::istreambuf_iterator<char>(g), {}), csv);
    std::filesystem::remove(path);
}

// ---- pond writes, stop-all, observations, events ------------------------------------------------

TEST(CtlCli, PauseAndResume) {
    Runner r;
    r.gateway.answers = {answer({{"id", "p/1"}, {"name", "N"}, {"paused", true}}),
                         answer({{"id", "p/1"}, {"name", "N"}, {"paused", false}})};
    EXPECT_EQ(r.run({"pause", "--pond", "p/1", "--reason", "harvest"}), 0) << r.err;
    EXPECT_EQ(r.call(0).method, "POST");
    EXPECT_EQ(r.call(0).target, "/api/v1/ponds/p%2F1/pause");
    EXPECT_EQ(r.call(0).body_json(), json({{"reason", "harvest"}}));
    EXPECT_EQ(r.out, "pond p/1 (N): paused\n");
    EXPECT_EQ(r.run({"resume", "--pond", "p/1"}), 0);
    EXPECT_EQ(r.call(1).target, "/api/v1/ponds/p%2F1/resume");
    EXPECT_EQ(r.call(1).body_json(), json::object());
    EXPECT_EQ(r.out, "pond p/1 (N): not paused\n");
    Runner r2;
    EXPECT_EQ(r2.run({"pause", "--pond", "p1"}), 1);  // a pause needs a reason
}

TEST(CtlCli, StopAllAsksUnlessYes) {
    Runner r;
    r.input = "no\n";
    EXPECT_EQ(r.run({"stop-all", "--reason", "storm"}), 1);
    EXPECT_TRUE(r.gateway.calls.empty());
    EXPECT_NE(r.err.find("[y/N]"), std::string::npos);

    r.input = "";  // stdin at its end (a script without --yes)
    EXPECT_EQ(r.run({"stop-all", "--reason", "storm"}), 1);
    EXPECT_TRUE(r.gateway.calls.empty());
    EXPECT_NE(r.err.find("--yes"), std::string::npos) << r.err;

    r.input = "yes\n";
    r.gateway.answers = {answer({{"stopped", 4}})};
    EXPECT_EQ(r.run({"stop-all", "--reason", "storm"}), 0) << r.err;
    ASSERT_EQ(r.gateway.calls.size(), 1u);
    EXPECT_EQ(r.call(0).target, "/api/v1/stop-all");
    EXPECT_EQ(r.call(0).body_json(), json({{"reason", "storm"}}));

    EXPECT_NE(r.out.find("  stopped: 4\n"), std::string::npos) << r.out;

    r.input = "";
    r.gateway.answers = {answer({{"stopped", 4}})};
    EXPECT_EQ(r.run({"stop-all", "--reason", "storm", "--yes"}), 0) << r.err;
    EXPECT_EQ(r.gateway.calls.size(), 2u);
}

TEST(CtlCli, ObserveBody) {
    Runner r;
    r.gateway.answers = {answer({{"id", 17},
                                 {"pond", "p1"},
                                 {"zone", "z2"},
                                 {"kind", "tray_leftover_pct"},
                                 {"value", 12.5},
                                 {"at", "2026-03-01T07:00:00Z"}},
                                201),
                         answer({{"id", 18}}, 201)};
    EXPECT_EQ(r.run({"observe", "--pond", "p1", "--zone", "z2", "--kind", "tray_leftover_pct", "--value", "12.5"}), 0)
        << r.err;
    EXPECT_EQ(r.call(0).target, "/api/v1/observations");
    EXPECT_EQ(r.call(0).body_json(),
              json({{"pond", "p1"}, {"zone", "z2"}, {"kind", "tray_leftover_pct"}, {"value", 12.5}}));
    EXPECT_EQ(r.out, "observation 17: pond p1 zone z2 tray_leftover_pct = 12.50 at 2026-03-01T07:00:00Z\n");
    EXPECT_EQ(
        r.run({"observe", "--pond", "p1", "--kind", "do_mg_l", "--value", "4.2", "--at", "2026-03-01T05:00:00+07:00"}),
        0);
    EXPECT_FALSE(r.call(1).body_json().contains("zone"));
    EXPECT_EQ(r.call(1).body_json()["at"], "2026-03-01T05:00:00+07:00");
    EXPECT_EQ(r.run({"observe", "--pond", "p1", "--kind", "do_mg_l", "--value", "4.2", "--at", "5am"}), 1);
}

TEST(CtlCli, EventsAndAck) {
    Runner r;
    r.gateway.answers = {answer({{"items", json::array()}, {"next_cursor", nullptr}}), answer({{"id", 9},
                                                                                               {"severity", "alarm"},
                                                                                               {"kind", "jam"},
                                                                                               {"text", "auger jammed"},
                                                                                               {"acked_by", "ana"},
                                                                                               {"acked_at", "t"}})};
    EXPECT_EQ(r.run({"events", "--active", "--limit", "10"}), 0) << r.err;
    EXPECT_EQ(r.call(0).target, "/api/v1/events?active=true&limit=10");
    EXPECT_EQ(r.run({"ack", "9"}), 0) << r.err;
    EXPECT_EQ(r.call(1).method, "POST");
    EXPECT_EQ(r.call(1).target, "/api/v1/events/9/ack");
    EXPECT_EQ(r.call(1).body, "");
    EXPECT_EQ(r.out, "event 9 [alarm] jam: auger jammed — acknowledged by ana at t\n");
}

// ---- health and failures --------------------------------------------------------------------------

TEST(CtlCli, HealthDegradedPrintsChecksAndExitsThree) {
    Runner r;
    r.gateway.answers = {answer({{"status", "degraded"}, {"checks", {{"store", "ok"}, {"dds", "no bridge"}}}}, 503)};
    EXPECT_EQ(r.run({"health"}), 3);
    EXPECT_NE(r.out.find("status: degraded"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("dds    no bridge"), std::string::npos) << r.out;
}

TEST(CtlCli, ExitCodesOfServerErrorsAndConnectionFailures) {
    Runner r;
    r.gateway.answers = {problem(500, "Internal error", "store is read-only")};
    EXPECT_EQ(r.run({"events"}), 3);
    EXPECT_EQ(r.err, "feederctl: Internal error: store is read-only\n");

    r.gateway.answers = {problem(404, "Not found", "no pond p9")};
    EXPECT_EQ(r.run({"plan", "--pond", "p9"}), 2);

    r.gateway.handler = [](const Call&) -> HttpResult {
        throw ConnectionError(
            "cannot connect to 127.0.0.1:8080: Connection refused — is feeder-gateway running? (--url)", false);
    };
    EXPECT_EQ(r.run({"status"}), 4);
    EXPECT_EQ(r.err,
              "feederctl: cannot connect to 127.0.0.1:8080: Connection refused — is feeder-gateway running? (--url)\n");
}

TEST(CtlCli, MalformedFieldTypesFromTheGatewayDoNotCrash) {
    Runner r;
    // a dose whose status is a number: rendering must not throw out of run()
    r.gateway.answers = {answer({{"id", 1}, {"status", 5}}, 201), answer({{"id", 1}, {"status", 5}})};
    const int code = r.run({"dose", "--dispenser", "d1", "--grams", "1", "--wait"});
    EXPECT_EQ(code, 3) << r.err;
    EXPECT_NE(r.err.find("unexpected answer"), std::string::npos) << r.err;
}
