// feederctl's command line: options, subcommands and their mapping onto the REST API.
#pragma once

#include <chrono>
#include <ctime>
#include <functional>
#include <iosfwd>
#include <optional>
#include <string>

#include "feeder/ctl/http_client.hpp"

namespace feeder::ctl {

// Everything run() touches besides the transport, so tests see its output and drive its input.
struct Io {
    std::ostream& out;  // results (tables, JSON, CSV)
    std::ostream& err;  // errors, prompts, dose progress
    std::istream& in;   // the stop-all confirmation
    std::function<std::optional<std::string>(const std::string&)> getenv;
    std::function<void(std::chrono::milliseconds)> sleep;                  // between polls of dose --wait
    std::function<std::time_t()> now = [] { return std::time(nullptr); };  // for plan's default --date
};

// The process environment and real sleep.
std::optional<std::string> system_getenv(const std::string& name);
void system_sleep(std::chrono::milliseconds d);

// Parses argv and runs one subcommand; returns the exit code (see ExitCode in problem.hpp).
// Never throws.
int run(int argc, const char* const* argv, Io& io, const Transport& transport);

}  // namespace feeder::ctl
