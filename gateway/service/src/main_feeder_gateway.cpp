// feeder-gateway: the farm's gateway service — planner, scheduler, REST/WebSocket API, history, DDS link to the bridges.
#include <sys/stat.h>

#include <csignal>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>
#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/signal_set.hpp>
#include <boost/asio/steady_timer.hpp>

#include "feeder/api/api.hpp"
#include "feeder/api/http_server.hpp"
#include "feeder/service/core.hpp"
#include "feeder/service/dose_link.hpp"

namespace {

namespace asio = boost::asio;
using feeder::service::TimeMs;

struct Listen {
    std::string host = "0.0.0.0";
    std::uint16_t port = 8080;
};

Listen parse_listen(const std::string& s) {
    const auto colon = s.rfind(':');
    if (colon == std::string::npos) throw CLI::ValidationError("--listen", "expected HOST:PORT, e.g. 0.0.0.0:8080");
    Listen l;
    l.host = s.substr(0, colon);
    const std::string port = s.substr(colon + 1);
    try {
        const long p = std::stol(port);
        if (p < 0 || p > 65535) throw std::out_of_range("port");
        l.port = static_cast<std::uint16_t>(p);
    } catch (const std::exception&) {
        throw CLI::ValidationError("--listen", "port must be 0..65535, got '" + port + "'");
    }
    if (l.host.empty()) l.host = "0.0.0.0";
    return l;
}

// Re-arms itself every second: the scheduler and the dose watchdogs.
void schedule_tick(asio::steady_timer& t, feeder::service::GatewayCore& core) {
    t.expires_after(std::chrono::seconds(1));
    t.async_wait([&t, &core](const boost::system::error_code& ec) {
        if (ec) return;
        core.tick();
        schedule_tick(t, core);
    });
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{
        "feeder-gateway: plans and schedules the farm's meals, doses them through the bridges (DDS), "
        "serves the REST/WebSocket API and the dashboard, and records all dispensing history"};
    std::string config, listen_text = "0.0.0.0:8080", data = "/var/lib/feeder", web, log_level = "info";
    std::string start_time, port_file;
    int domain = -1, threads = 2, audit_retention_days = 400;
    double time_scale = 1.0;
    bool no_dds = false, reset_farm = false;
    double rate = 20.0;
    int handover_ahead_min = feeder::service::kDefaultHandoverAheadMin, line_grace_min = 15, line_window_min = 60;
    double meal_cap = 1.10, day_cap = 1.10;
    app.add_option("--config", config, "farm configuration (feeder-farm/1 JSON), e.g. /etc/feeder/farm.json")
        ->required()
        ->check(CLI::ExistingFile);
    app.add_option("--listen", listen_text, "HOST:PORT of the HTTP API and dashboard (port 0: any free port)");
    app.add_option("--data", data, "state directory: gateway.db (SQLite history) lives here");
    app.add_option("--web", web, "built dashboard files (web/dist) to serve at /");
    app.add_option("--domain", domain, "DDS domain id (default: Cyclone's default domain)");
    app.add_flag("--no-dds", no_dds, "run without the DDS link (API and planning only; nothing is dosed)");
    app.add_option("--threads", threads, "I/O threads of the HTTP server")->check(CLI::Range(1, 16));
    app.add_option("--rate-limit", rate, "requests per second per client (0 = off)");
    app.add_flag("--reset-farm", reset_farm, "load --config even if the store holds a model edited through the API");
    app.add_option("--time-scale", time_scale,
                   "run the farm clock this many times faster than real time (simulation and demos)")
        ->check(CLI::Range(1.0, 100000.0));
    app.add_option("--start-time", start_time, "with --time-scale: the farm time to start at (RFC 3339)");
    app.add_option("--audit-retention-days", audit_retention_days,
                   "delete audit rows older than this many days (default 400)")
        ->check(CLI::Range(1, 100000));
    app.add_option("--handover-ahead-min", handover_ahead_min,
                   "hand the meals due within this many farm minutes to the bridges ahead, so a line feeds them "
                   "if the gateway is gone (0 = off; default 120: the next meal of every pond; a handed-over meal's "
                   "plan is fixed when handed over)")
        ->check(CLI::Range(0, 2880));
    app.add_option("--line-grace-min", line_grace_min,
                   "a bridge feeds a handed-over meal on its own once it is this many farm minutes past its time "
                   "and the gateway has been silent that long")
        ->check(CLI::Range(1, 240));
    app.add_option("--line-window-min", line_window_min,
                   "a bridge starts no dose of a handed-over meal later than this many farm minutes after its time")
        ->check(CLI::Range(1, 720));
    app.add_option("--line-meal-cap", meal_cap, "most a unit feeds on its own in a meal, as a fraction of its plan")
        ->check(CLI::Range(0.5, 2.0));
    app.add_option("--line-day-cap", day_cap, "most a unit feeds on its own in a day, as a fraction of its plan")
        ->check(CLI::Range(0.5, 2.0));
    app.add_option("--port-file", port_file, "write the bound HTTP port to this file once listening");
    app.add_option("--log-level", log_level, "trace, debug, info, warn, error");
    CLI11_PARSE(app, argc, argv);
    // Nothing the gateway creates is for other users (issue 17: started by hand with umask 000, gateway.db came out
    // 0644): others lose every bit whatever the caller's umask; the store makes gateway.db 0600 by itself too.
    ::umask(::umask(0) | 027);

    spdlog::set_default_logger(spdlog::stderr_color_mt("feeder-gateway"));
    spdlog::set_level(spdlog::level::from_str(log_level));

    try {
        const Listen listen = parse_listen(listen_text);
        feeder::service::CoreOptions co;
        co.config_path = config;
        co.data_dir = data;
        co.reset_farm = reset_farm;
        co.audit_retention_days = audit_retention_days;
        if (line_window_min <= line_grace_min)
            throw std::invalid_argument("--line-window-min (" + std::to_string(line_window_min) +
                                        ") must be more than --line-grace-min (" + std::to_string(line_grace_min) +
                                        "): the line needs time to feed after the grace");
        co.handover_ahead_ms = static_cast<std::int64_t>(handover_ahead_min) * 60'000;
        co.line_grace_ms = static_cast<std::int64_t>(line_grace_min) * 60'000;
        co.line_window_ms = static_cast<std::int64_t>(line_window_min) * 60'000;
        co.meal_cap = meal_cap;
        co.day_cap = day_cap;
        if (time_scale != 1.0 || !start_time.empty()) {
            TimeMs start = feeder::service::FarmClock().now_ms();
            if (!start_time.empty()) {
                start = feeder::service::parse_utc(start_time);
                if (start < 0)
                    throw std::invalid_argument("--start-time must be RFC 3339, e.g. 2026-12-13T05:55:00+07:00");
            }
            co.clock = feeder::service::FarmClock(start, time_scale);
            spdlog::warn("simulated farm clock: starts at {}, runs x{}", feeder::service::format_utc(start),
                         time_scale);
        }
        feeder::service::GatewayCore core(std::move(co));

        asio::io_context ioc(threads);
        // The core's own thread: the bridges' reports and the tick run there, one at a time, never on the
        // HTTP threads. A report or a tick that waits for the store (a dose's commit) then holds no request up
        // (issue 16: with both on the HTTP threads, two progress reports waiting for their fsync stalled the API).
        asio::io_context core_ioc(1);
        auto core_work = asio::make_work_guard(core_ioc);
        // Dose results are committed by the store's writer and handed back here: the core never waits for them.
        core.set_executor([&core_ioc](std::function<void()> f) { asio::post(core_ioc, std::move(f)); });
        std::unique_ptr<feeder::service::DoseLink> link;
        if (!no_dds) {
            link = feeder::service::make_dds_link(
                domain, core, [&core_ioc](std::function<void()> f) { asio::post(core_ioc, std::move(f)); });
            core.set_link(link.get());
        } else {
            spdlog::warn("--no-dds: no bridge is reachable, nothing will be dosed");
        }

        feeder::api::ApiOptions ao;
        ao.rate_per_s = rate;
        ao.rate_burst = rate * 2;
        feeder::api::Api api(core, ao);
        feeder::api::ServerOptions so;
        so.address = listen.host;
        so.port = listen.port;
        so.web_root = web;
        feeder::api::HttpServer server(ioc, api, so);
        spdlog::info("listening on http://{}:{}/ (API under /api/v1)", listen.host, server.port());
        if (!port_file.empty()) {
            const std::string tmp = port_file + ".tmp";
            std::ofstream(tmp) << server.port() << "\n";
            std::rename(tmp.c_str(), port_file.c_str());
        }

        core.start();
        asio::steady_timer tick(core_ioc);
        schedule_tick(tick, core);

        asio::signal_set signals(ioc, SIGINT, SIGTERM);
        signals.async_wait([&](const boost::system::error_code&, int sig) {
            spdlog::info("signal {}: stopping", sig);
            asio::post(core_ioc, [&] { tick.cancel(); });
            server.stop();
            ioc.stop();
        });

        std::thread core_thread([&core_ioc] { core_ioc.run(); });
        std::vector<std::thread> pool;
        for (int i = 1; i < threads; ++i) pool.emplace_back([&ioc] { ioc.run(); });
        ioc.run();
        for (auto& t : pool) t.join();
        core_work.reset();
        core_ioc.stop();
        core_thread.join();
        core.set_executor({});  // the results still queued: committed and reported while the stream is alive
        core.set_link(nullptr);
        link.reset();  // joins the DDS threads before the core goes
        spdlog::info("stopped");
        return 0;
    } catch (const std::exception& e) {
        std::cerr << "feeder-gateway: " << e.what() << "\n";
        return 1;
    }
}
