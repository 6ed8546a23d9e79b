// feederctl's command line on CLI11: global options, one function per subcommand, errors to exit codes.
#include "feeder/ctl/cli.hpp"

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <limits>
#include <random>
#include <regex>
#include <thread>

#include <CLI/CLI.hpp>

#include "feeder/ctl/client.hpp"
#include "feeder/ctl/files.hpp"
#include "feeder/ctl/local_date.hpp"
#include "feeder/ctl/problem.hpp"
#include "feeder/ctl/render.hpp"
#include "feeder/ctl/table.hpp"
#include "feeder/ctl/url.hpp"

namespace feeder::ctl {

std::optional<std::string> system_getenv(const std::string& name) {
    const char* v = std::getenv(name.c_str());
    if (v == nullptr) return std::nullopt;
    return std::string(v);
}

void system_sleep(std::chrono::milliseconds d) { std::this_thread::sleep_for(d); }

namespace {

constexpr const char* kDefaultUrl = "http://127.0.0.1:8080";
// Lists without a --limit (ponds, dispensers, a day's meals) are small; this only stops a runaway.
constexpr std::size_t kAllRows = 100000;
// Polls of dose --wait that may fail in a row (a gateway restart) before giving up.
constexpr int kPollFailures = 3;

const char* kDescription =
    "feederctl: command-line client of the feeder gateway's REST API (/api/v1).\n"
    "Speaks plain http:// to the gateway on the farm LAN; TLS, where wanted, is expected from a reverse proxy\n"
    "in front of the gateway. Results go to stdout (tables, or the API's JSON with --json), errors and\n"
    "progress to stderr.";

const char* kFooter =
    "Environment: FEEDER_URL (default for --url), FEEDER_TOKEN (default token).\n"
    "A token given with --token is visible to other users in ps: prefer --token-file (mode 600) or FEEDER_TOKEN.\n"
    "Exit codes: 0 done; 1 usage error (arguments, token file, local file); 2 refused by the gateway (4xx);\n"
    "3 gateway failed (5xx) or answered something unreadable; 4 no answer (not running, wrong --url, network,\n"
    "--timeout); 5 dose --wait: the dose ended without being delivered, or did not end within --wait-timeout.";

struct Globals {
    std::string url;
    std::string token;
    std::string token_file;
    bool json = false;
    double timeout_s = 10;
};

struct Ctx {
    Io& io;
    ApiClient api;
    bool json;
};

// ---- validators ---------------------------------------------------------------------------

const CLI::Validator kFinitePositive(
    [](std::string& s) -> std::string {
        try {
            std::size_t used = 0;
            const double v = std::stod(s, &used);
            if (used == s.size() && std::isfinite(v) && v > 0) return {};
        } catch (const std::exception&) {}
        return "must be a number above 0, not '" + s + "'";
    },
    "POSITIVE");

// An empty id would otherwise drop the filter and quietly list everything.
const CLI::Validator kNonEmpty(
    [](std::string& s) { return s.empty() ? std::string("must not be empty") : std::string(); }, "");

const CLI::Validator kFinite(
    [](std::string& s) -> std::string {
        try {
            std::size_t used = 0;
            const double v = std::stod(s, &used);
            if (used == s.size() && std::isfinite(v)) return {};
        } catch (const std::exception&) {}
        return "must be a number, not '" + s + "'";
    },
    "NUMBER");

const CLI::Validator kDate(
    [](std::string& s) -> std::string {
        static const std::regex re(R"(\d{4}-(0[1-9]|1[0-2])-(0[1-9]|[12]\d|3[01]))");
        return std::regex_match(s, re) ? std::string() : "must be a date YYYY-MM-DD, not '" + s + "'";
    },
    "YYYY-MM-DD");

// The API takes a farm-local day or an RFC 3339 instant for from/to.
const CLI::Validator kDateOrTime(
    [](std::string& s) -> std::string {
        static const std::regex re(
            R"(\d{4}-(0[1-9]|1[0-2])-(0[1-9]|[12]\d|3[01])([Tt]\d{2}:\d{2}:\d{2}(\.\d+)?([Zz]|[+-]\d{2}:\d{2}))?)");
        return std::regex_match(s, re) ? std::string()
                                       : "must be YYYY-MM-DD or RFC 3339 (2026-03-01T06:00:00Z), not '" + s + "'";
    },
    "DATE|RFC3339");

std::optional<std::string> opt(const std::string& s) { return s.empty() ? std::nullopt : std::optional(s); }

// A request id for POST /doses when none is given, so that the operator can repeat a command
// whose answer was lost without dosing twice (the gateway returns the first dose for the id).
std::string new_request_id() {
    std::random_device rd;
    std::uniform_int_distribution<int> byte(0, 255);
    unsigned char b[16];
    for (auto& x : b) x = static_cast<unsigned char>(byte(rd));
    b[6] = static_cast<unsigned char>((b[6] & 0x0f) | 0x40);  // UUID version 4
    b[8] = static_cast<unsigned char>((b[8] & 0x3f) | 0x80);  // RFC 4122 variant
    static const char* hex = "0123456789abcdef";
    std::string s;
    for (int i = 0; i < 16; ++i) {
        if (i == 4 || i == 6 || i == 8 || i == 10) s += '-';
        s += hex[b[i] >> 4];
        s += hex[b[i] & 15];
    }
    return s;
}

void print_json(Ctx& c, const json& j) { c.io.out << j.dump(2, ' ', false, json::error_handler_t::replace) << '\n'; }

std::string id_text(const json& id) { return id.is_string() ? id.get<std::string>() : id.dump(); }

std::string check_token(const std::string& token, const char* from) {
    for (unsigned char ch : token)
        if (ch < 0x21 || ch == 0x7f)
            throw UsageError(std::string("the token from ") + from + " holds blanks or control characters");
    return token;
}

// ---- commands -------------------------------------------------------------------------------

int cmd_status(Ctx& c) {
    const json farm = c.api.get(Target("/farm"));
    const json ponds = c.api.list(Target("/ponds"), kAllRows, 0);
    const json dispensers = c.api.list(Target("/dispensers"), kAllRows, 0);
    if (c.json)
        print_json(c, {{"farm", farm}, {"ponds", ponds}, {"dispensers", dispensers}});
    else
        c.io.out << render_status(farm, ponds, dispensers);
    return kExitOk;
}

struct DoseArgs {
    std::string dispenser;
    double grams = 0;
    std::string controller;
    std::string request_id;
    bool wait = false;
    double poll_s = 1;
    double wait_s = 900;  // a dose stuck in pending (bridge down) must not hang a script forever
};

int cmd_dose(Ctx& c, const DoseArgs& a) {
    const std::string request_id = a.request_id.empty() ? new_request_id() : a.request_id;
    json body = {{"dispenser", a.dispenser}, {"target_g", a.grams}};
    if (!a.controller.empty()) body["controller"] = a.controller;
    body["request_id"] = request_id;

    HttpResult posted;
    try {
        posted = c.api.call("POST", "/doses", body.dump());
    } catch (const ConnectionError& e) {
        if (!e.sent()) throw;
        throw ConnectionError(std::string(e.what()) + "; the dose may have been made — repeat with --request-id " +
                                  request_id + " to get it instead of dosing twice",
                              true);
    }
    // 201: a new dose; 200: the dose made earlier with this request_id.
    const json answer = json::parse(posted.body, nullptr, /*allow_exceptions=*/false);
    json dose = answer.is_object() && answer.contains("dose") ? answer["dose"] : answer;  // {dose, created} taken too
    const bool created =
        answer.is_object() && answer.contains("created") ? answer["created"] != false : posted.status == 201;
    if (!dose.is_object() || !dose.contains("id")) throw BadAnswer("the answer to POST /doses holds no dose id");

    if (!a.wait) {
        if (c.json)
            print_json(c, dose);
        else
            c.io.out << (created ? "" : "request id " + sanitize(request_id) + " was used before; ")
                     << describe_dose(dose);
        return kExitOk;
    }

    const std::string id = id_text(dose["id"]);
    // at least 50 ms: --poll 0.0001 must not become a busy loop against the gateway
    const auto poll = std::chrono::milliseconds(std::max(50LL, static_cast<long long>(a.poll_s * 1000)));
    std::string last = progress_line(dose, nullptr);
    c.io.err << last << std::flush;
    int failures = 0;
    // Time waited is counted in polls slept: requests on the LAN take milliseconds, and the count
    // does not depend on the clock (tests sleep no real time).
    const auto give_up = std::chrono::milliseconds(static_cast<long long>(a.wait_s * 1000));
    std::chrono::milliseconds waited{0};
    while (!dose_is_final(dose.value("status", std::string()))) {
        if (waited >= give_up) {
            if (c.json)
                print_json(c, dose);
            else
                c.io.out << describe_dose(dose);
            c.io.err << "feederctl: dose " << sanitize(id) << " did not end within " << fixed(a.wait_s, 0)
                     << " s (--wait-timeout); it goes on at the gateway (GET /api/v1/doses/" << sanitize(id) << ")\n";
            return kExitNotDelivered;
        }
        c.io.sleep(poll);
        waited += poll;
        try {
            dose = c.api.get(Target("/doses" + segment(id)));
            failures = 0;
        } catch (const HttpFailure& f) {
            // Two requests a poll may meet the rate limit: wait as told instead of giving up on the dose.
            if (f.result().status != 429) throw;
            const std::string after = header_value(f.result().headers, "Retry-After");
            const long s = std::strtol(after.c_str(), nullptr, 10);
            const auto pause = s > 0 && s < 600 ? std::chrono::milliseconds(s * 1000) : poll;
            c.io.sleep(pause);
            waited += pause;
            continue;
        } catch (const ConnectionError& e) {
            if (++failures >= kPollFailures)
                throw ConnectionError(std::string(e.what()) + "; dose " + id +
                                          " was made and goes on without feederctl (GET /api/v1/doses/" + id + ")",
                                      true);
            c.io.err << "feederctl: " << e.what() << " — trying again\n";
            continue;
        }
        json dispenser;
        const std::string status = dose.value("status", std::string());
        if (status == "sent" || status == "running") {
            // Progress is a nicety: a failed look at the dispenser must not end the wait.
            try {
                dispenser = c.api.get(Target("/dispensers" + segment(dose.value("dispenser", a.dispenser))));
            } catch (const ConnectionError&) {
            } catch (const HttpFailure&) {
            } catch (const BadAnswer&) {}
        }
        const std::string line = progress_line(dose, dispenser);
        if (line != last) c.io.err << line << std::flush;
        last = line;
    }

    if (c.json)
        print_json(c, dose);
    else
        c.io.out << describe_dose(dose);
    if (dose.value("status", std::string()) == "delivered") return kExitOk;
    c.io.err << "feederctl: dose " << sanitize(id) << " was not delivered: " << cell_field(dose, "status")
             << (dose.contains("fault") && !dose["fault"].is_null() ? " (" + cell_field(dose, "fault") + ")" : "")
             << '\n';
    return kExitNotDelivered;
}

int cmd_plan(Ctx& c, const std::string& pond, std::string date) {
    if (date.empty()) {
        // The API wants a date: today where the farm is, which need not be where the operator is.
        const json farm = c.api.get(Target("/farm"));
        const std::string tz = farm.is_object() && farm.contains("timezone") && farm["timezone"].is_string()
                                   ? farm["timezone"].get<std::string>()
                                   : std::string();
        const auto today = local_date(tz, c.io.now());
        if (!today)
            throw UsageError("the farm's time zone '" + sanitize(tz) +
                             "' is not in this machine's tz database; give --date YYYY-MM-DD");
        date = *today;
    }
    const json plan = c.api.get(Target("/plans").param("pond", pond).param("date", date));
    if (c.json)
        print_json(c, plan);
    else
        c.io.out << render_plan(plan);
    return kExitOk;
}

int cmd_meals(Ctx& c, const std::string& date, const std::string& pond) {
    const json items = c.api.list(Target("/meals").param("date", opt(date)).param("pond", opt(pond)), kAllRows);
    if (c.json)
        print_json(c, items);
    else
        c.io.out << render_meals(items);
    return kExitOk;
}

struct HistoryArgs {
    std::string pond, zone, dispenser, status, from, to;
    std::size_t limit = 50;
};

int cmd_history(Ctx& c, const HistoryArgs& a) {
    const Target t = Target("/doses")
                         .param("pond", opt(a.pond))
                         .param("zone", opt(a.zone))
                         .param("dispenser", opt(a.dispenser))
                         .param("status", opt(a.status))
                         .param("from", opt(a.from))
                         .param("to", opt(a.to));
    const json items = c.api.list(t, a.limit);
    if (c.json)
        print_json(c, items);
    else
        c.io.out << render_doses(items);
    return kExitOk;
}

int cmd_export(Ctx& c, const std::string& from, const std::string& to, const std::string& pond,
               const std::string& output) {
    const Target t = Target("/export/doses.csv").param("from", from).param("to", to).param("pond", opt(pond));
    const HttpResult r = c.api.call("GET", t.str(), {}, "text/csv");
    if (output.empty() || output == "-") {
        c.io.out << r.body << std::flush;
        return kExitOk;
    }
    try {
        write_file_atomically(output, r.body);
    } catch (const std::runtime_error& e) {
        throw UsageError(e.what());
    }
    std::size_t lines = 0;
    for (char ch : r.body) lines += ch == '\n';
    if (!r.body.empty() && r.body.back() != '\n') ++lines;
    c.io.err << "wrote " << (lines > 0 ? lines - 1 : 0) << " doses to " << output << '\n';
    return kExitOk;
}

int cmd_pause(Ctx& c, const std::string& pond, const std::string& reason, bool paused) {
    json body = json::object();
    if (!reason.empty()) body["reason"] = reason;
    const json answer = c.api.post("/ponds" + segment(pond) + (paused ? "/pause" : "/resume"), body);
    if (c.json)
        print_json(c, answer);
    else
        c.io.out << describe_pond(answer.is_object() && answer.contains("id") ? answer
                                                                              : json{{"id", pond}, {"paused", paused}});
    return kExitOk;
}

int cmd_stop_all(Ctx& c, const std::string& reason, bool yes) {
    if (!yes) {
        c.io.err << "Stop every dispenser now and pause every pond? [y/N] " << std::flush;
        std::string line;
        if (!std::getline(c.io.in, line))
            throw UsageError("stop-all not confirmed (no answer on stdin); give --yes to stop without asking");
        const auto b = line.find_first_not_of(" \t\r");
        line = b == std::string::npos ? "" : line.substr(b, line.find_last_not_of(" \t\r") - b + 1);
        if (line != "y" && line != "Y" && line != "yes" && line != "YES" && line != "Yes") {
            c.io.err << "feederctl: not stopped\n";
            return kExitUsage;
        }
    }
    const json answer = c.api.post("/stop-all", json{{"reason", reason}});
    if (c.json)
        print_json(c, answer);
    else {
        c.io.out << "stop-all sent: every dispenser stops now and every pond is paused (resume each pond with "
                    "feederctl resume --pond P)\n";
        // StopAllResult is "what was stopped and paused", with no fixed fields: show whatever it holds.
        if (answer.is_object())
            for (const auto& [k, v] : answer.items()) c.io.out << "  " << sanitize(k) << ": " << cell(v) << '\n';
    }
    return kExitOk;
}

struct ObserveArgs {
    std::string pond, zone, kind, at;
    double value = 0;
};

int cmd_observe(Ctx& c, const ObserveArgs& a) {
    json body = {{"pond", a.pond}, {"kind", a.kind}, {"value", a.value}};
    if (!a.zone.empty()) body["zone"] = a.zone;
    if (!a.at.empty()) body["at"] = a.at;
    const json answer = c.api.post("/observations", body);
    if (c.json)
        print_json(c, answer);
    else
        c.io.out << describe_observation(answer);
    return kExitOk;
}

int cmd_events(Ctx& c, bool active, std::size_t limit) {
    const json items = c.api.list(
        Target("/events").param("active", active ? std::optional<std::string>("true") : std::nullopt), limit);
    if (c.json)
        print_json(c, items);
    else
        c.io.out << render_events(items);
    return kExitOk;
}

int cmd_ack(Ctx& c, std::int64_t id) {
    const json answer = c.api.post("/events/" + std::to_string(id) + "/ack");
    if (c.json)
        print_json(c, answer);
    else
        c.io.out << describe_event(answer);
    return kExitOk;
}

int cmd_health(Ctx& c) {
    json health;
    int code = kExitOk;
    try {
        health = c.api.get(Target("/healthz"));
    } catch (const HttpFailure& f) {
        // 503 carries the health document itself (which check failed), not a problem.
        const HttpResult& r = f.result();
        const json j = json::parse(r.body, nullptr, false);
        if (r.status != 503 || !j.is_object() || !j.contains("status") || j.contains("title")) throw;
        health = j;
        code = kExitServer;
    }
    if (c.json)
        print_json(c, health);
    else
        c.io.out << render_health(health);
    return code;
}

}  // namespace

int run(int argc, const char* const* argv, Io& io, const Transport& transport) {
    CLI::App app(kDescription, "feederctl");
    app.footer(kFooter);
    app.require_subcommand(1);
    app.fallthrough();  // global options also after the subcommand: feederctl status --json
    app.failure_message([](const CLI::App* a, const CLI::Error& e) {
        std::string msg = std::string("feederctl: ") + e.what() + "\n";
        msg += "Run with --help for more information.\n";
        (void)a;
        return msg;
    });

    Globals g;
    app.add_option(
           "--url", g.url,
           "gateway address http://HOST[:PORT][/PREFIX] (default $FEEDER_URL or " + std::string(kDefaultUrl) + ")")
        ->check(kNonEmpty)
        ->take_last();  // an alias with --url and one more --url on the line: the last one counts
    auto* tok =
        app.add_option("--token", g.token, "bearer token (default $FEEDER_TOKEN)")->check(kNonEmpty)->take_last();
    auto* tokf = app.add_option("--token-file", g.token_file, "read the bearer token from PATH (must be mode 600)")
                     ->check(kNonEmpty)
                     ->take_last();
    tok->excludes(tokf);
    app.add_flag("--json", g.json, "print the API's JSON instead of tables");
    app.add_option("--timeout", g.timeout_s, "seconds for each request (default 10; raise for a big export)")
        ->check(kFinitePositive)
        ->take_last();

    auto* status = app.add_subcommand("status", "farm, ponds (paused?) and dispensers with their current dose");

    DoseArgs dose;
    auto* dose_cmd = app.add_subcommand("dose", "start a manual dose (POST /doses)");
    dose_cmd->add_option("--dispenser", dose.dispenser, "dispenser id")->required()->check(kNonEmpty);
    dose_cmd->add_option("--grams", dose.grams, "target mass in grams")->required()->check(kFinitePositive);
    dose_cmd->add_option("--controller", dose.controller, "dose controller (default: the dispenser's)")
        ->check(CLI::IsMember({"p", "fuzzy", "str"}));
    dose_cmd
        ->add_option("--request-id", dose.request_id,
                     "idempotency key: the same id returns the dose made the first time (default: a new UUID)")
        ->check(CLI::Validator(
            [](std::string& v) {
                return v.empty() || v.size() > 128 ? std::string("must be 1 to 128 characters") : std::string();
            },
            "1..128 CHARS"));
    dose_cmd->add_flag("--wait", dose.wait, "follow the dose until it ends; exit 0 only when delivered");
    dose_cmd->add_option("--poll", dose.poll_s, "seconds between polls with --wait (default 1)")
        ->check(kFinitePositive);
    dose_cmd
        ->add_option("--wait-timeout", dose.wait_s,
                     "give up waiting after this many seconds (default 900; the dose goes on; exit 5)")
        ->check(kFinitePositive);

    std::string plan_pond, plan_date;
    auto* plan = app.add_subcommand("plan", "preview a pond's feeding plan (nothing is dosed)");
    plan->add_option("--pond", plan_pond, "pond id")->required()->check(kNonEmpty);
    plan->add_option("--date", plan_date, "farm-local day (default: today in the farm's time zone)")->check(kDate);

    std::string meals_date, meals_pond;
    auto* meals = app.add_subcommand("meals", "meal runs of a day: status, planned and delivered mass");
    meals->add_option("--date", meals_date, "farm-local day (default: the gateway's today)")->check(kDate);
    meals->add_option("--pond", meals_pond, "only this pond")->check(kNonEmpty);

    HistoryArgs hist;
    auto* history = app.add_subcommand("history", "past doses, newest first as the gateway orders them");
    history->add_option("--pond", hist.pond, "only this pond")->check(kNonEmpty);
    history->add_option("--zone", hist.zone, "only this zone")->check(kNonEmpty);
    history->add_option("--dispenser", hist.dispenser, "only this dispenser")->check(kNonEmpty);
    history->add_option("--status", hist.status, "only doses in this status")
        ->check(CLI::IsMember({"pending", "sent", "running", "delivered", "aborted", "failed", "lost"}));
    history->add_option("--from", hist.from, "from this day or instant")->check(kDateOrTime);
    history->add_option("--to", hist.to, "up to this day or instant")->check(kDateOrTime);
    history->add_option("--limit", hist.limit, "print at most N doses (default 50; pages are followed)")
        ->check(CLI::Range(std::size_t{1}, kAllRows));

    std::string ex_from, ex_to, ex_pond, ex_out;
    auto* exp = app.add_subcommand("export", "doses as CSV (GET /export/doses.csv)");
    exp->add_option("--from", ex_from, "from this day or instant")->required()->check(kDateOrTime);
    exp->add_option("--to", ex_to, "up to this day or instant")->required()->check(kDateOrTime);
    exp->add_option("--pond", ex_pond, "only this pond")->check(kNonEmpty);
    exp->add_option("-o,--output", ex_out, "write to FILE (atomically: all or nothing) instead of stdout")
        ->check(kNonEmpty);

    std::string pause_pond, pause_reason;
    auto* pause = app.add_subcommand("pause", "start no new doses in a pond (running ones finish)");
    pause->add_option("--pond", pause_pond, "pond id")->required()->check(kNonEmpty);
    pause->add_option("--reason", pause_reason, "why, for the audit log and the other operators")
        ->required()
        ->check(kNonEmpty);

    std::string resume_pond, resume_reason;
    auto* resume = app.add_subcommand("resume", "let a paused pond feed again");
    resume->add_option("--pond", resume_pond, "pond id")->required()->check(kNonEmpty);
    resume->add_option("--reason", resume_reason, "why (optional)")->check(kNonEmpty);

    std::string stop_reason;
    bool stop_yes = false;
    auto* stop = app.add_subcommand("stop-all", "stop every dispenser now and pause every pond");
    stop->add_option("--reason", stop_reason, "why, for the audit log")->required()->check(kNonEmpty);
    stop->add_flag("-y,--yes", stop_yes, "do not ask for confirmation");

    ObserveArgs obs;
    auto* observe = app.add_subcommand("observe", "record an observation (tray check, sampling, water reading)");
    observe->add_option("--pond", obs.pond, "pond id")->required()->check(kNonEmpty);
    observe->add_option("--zone", obs.zone, "zone id (for tray and zone readings)")->check(kNonEmpty);
    observe->add_option("--kind", obs.kind, "what was observed")
        ->required()
        ->check(CLI::IsMember({"tray_leftover_pct", "shrimp_count", "activity_index", "do_mg_l", "temperature_c"}));
    observe->add_option("--value", obs.value, "the value, in the unit of the kind")->required()->check(kFinite);
    observe->add_option("--at", obs.at, "when it was observed, RFC 3339 (default: now, by the gateway)")
        ->check(CLI::Validator(
            [](std::string& v) {
                static const std::regex re(R"(\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?(Z|[+-]\d{2}:\d{2}))");
                return std::regex_match(v, re) ? std::string() : "must be RFC 3339, e.g. 2026-03-01T06:30:00Z";
            },
            "RFC3339"));

    bool ev_active = false;
    std::size_t ev_limit = 50;
    auto* events = app.add_subcommand("events", "events and alarms, newest first");
    events->add_flag("--active", ev_active, "only alarms not yet cleared or acknowledged");
    events->add_option("--limit", ev_limit, "print at most N events (default 50)")
        ->check(CLI::Range(std::size_t{1}, kAllRows));

    std::int64_t ack_id = 0;
    auto* ack = app.add_subcommand("ack", "acknowledge an alarm");
    ack->add_option("ID", ack_id, "event id")
        ->required()
        ->check(CLI::Range(std::int64_t{1}, std::numeric_limits<std::int64_t>::max()));

    auto* health = app.add_subcommand("health", "the gateway's health checks (exit 3 when not ok)");

    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        const int code = app.exit(e, io.out, io.err);
        return code == 0 ? kExitOk : kExitUsage;
    }

    bool have_token = false;
    try {
        ClientOptions options;
        std::string url = g.url;
        if (url.empty()) url = io.getenv("FEEDER_URL").value_or("");
        if (url.empty()) url = kDefaultUrl;
        options.endpoint = parse_endpoint(url);
        if (!g.token.empty())
            options.token = check_token(g.token, "--token");
        else if (!g.token_file.empty())
            options.token = read_token_file(g.token_file);
        else
            options.token = check_token(io.getenv("FEEDER_TOKEN").value_or(""), "$FEEDER_TOKEN");
        have_token = !options.token.empty();
        options.timeout = std::chrono::milliseconds(
            std::max<long long>(1, static_cast<long long>(std::min(g.timeout_s, 86400.0) * 1000)));

        Ctx c{io, ApiClient(options, transport), g.json};
        if (*status) return cmd_status(c);
        if (*dose_cmd) return cmd_dose(c, dose);
        if (*plan) return cmd_plan(c, plan_pond, plan_date);
        if (*meals) return cmd_meals(c, meals_date, meals_pond);
        if (*history) return cmd_history(c, hist);
        if (*exp) return cmd_export(c, ex_from, ex_to, ex_pond, ex_out);
        if (*pause) return cmd_pause(c, pause_pond, pause_reason, true);
        if (*resume) return cmd_pause(c, resume_pond, resume_reason, false);
        if (*stop) return cmd_stop_all(c, stop_reason, stop_yes);
        if (*observe) return cmd_observe(c, obs);
        if (*events) return cmd_events(c, ev_active, ev_limit);
        if (*ack) return cmd_ack(c, ack_id);
        if (*health) return cmd_health(c);
        io.err << "feederctl: no command given (--help lists them)\n";
        return kExitUsage;
    } catch (const UsageError& e) {
        io.err << "feederctl: " << e.what() << '\n';
        return kExitUsage;
    } catch (const HttpFailure& f) {
        io.err << render_problem(f.result());
        if (f.result().status == 401 && !have_token)
            io.err << "  (no token was given: --token-file PATH or $FEEDER_TOKEN)\n";
        return exit_code_for_status(f.result().status);
    } catch (const ConnectionError& e) {
        io.err << "feederctl: " << e.what() << '\n';
        return kExitConnection;
    } catch (const BadAnswer& e) {
        io.err << "feederctl: " << e.what() << '\n';
        return kExitServer;
    } catch (const json::exception& e) {
        io.err << "feederctl: unexpected answer from the gateway: " << e.what() << '\n';
        return kExitServer;
    } catch (const std::exception& e) {
        io.err << "feederctl: " << e.what() << '\n';
        return kExitUsage;
    } catch (...) {
        io.err << "feederctl: unexpected error\n";
        return kExitUsage;
    }
}

}  // namespace feeder::ctl
