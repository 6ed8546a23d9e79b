// bench_store: dose inserts per second with synchronous=FULL vs NORMAL (WAL), printed as one JSON object.
//
// Usage: bench_store [dir] [max_doses] [seconds_per_mode]. dir must be on the disk the gateway
// uses (a tmpfs makes fsync free and both figures equal); default: the system temp dir.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include <unistd.h>

#include "feeder/store/store.hpp"

namespace fs = std::filesystem;
using namespace feeder::store;

namespace {

struct Result {
    long doses = 0;
    double seconds = 0;
};

Result run(const fs::path& file, StoreOptions::Sync sync, long max_doses, double max_seconds) {
    for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(file.string() + suffix);
    StoreOptions opt;
    opt.synchronous = sync;
    Result r;
    {
        auto store = Store::open(file.string(), opt);
        NewDose d;
        d.pond = "P1";
        d.zone = "P1-Z1";
        d.dispenser = "D1";
        d.bus = "rs485-0";
        d.unit_id = 1;
        d.target_g = 250;
        d.controller = "fuzzy";
        d.requested_by = "bench";
        d.local_day = "2026-12-13";
        const auto t0 = std::chrono::steady_clock::now();
        while (r.doses < max_doses) {
            d.created_at_ms = 1'800'000'000'000 + r.doses;
            store->create_dose(d);  // one transaction, one commit each: what the scheduler does
            ++r.doses;
            r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            if (r.seconds >= max_seconds) break;
        }
    }
    for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(file.string() + suffix);
    return r;
}

}  // namespace

int main(int argc, char** argv) {
    try {
        const fs::path dir = argc > 1 ? fs::path(argv[1]) : fs::temp_directory_path();
        const long max_doses = argc > 2 ? std::atol(argv[2]) : 2000;
        const double max_seconds = argc > 3 ? std::atof(argv[3]) : 3.0;
        const fs::path file = dir / ("bench_store_" + std::to_string(getpid()) + ".sqlite");
        const Result full = run(file, StoreOptions::Sync::kFull, max_doses, max_seconds);
        const Result normal = run(file, StoreOptions::Sync::kNormal, max_doses, max_seconds);
        auto obj = [](const Result& r) {
            char buf[160];
            std::snprintf(buf, sizeof buf, "{\"doses\": %ld, \"seconds\": %.3f, \"inserts_per_s\": %.1f}", r.doses,
                          r.seconds, r.seconds > 0 ? r.doses / r.seconds : 0.0);
            return std::string(buf);
        };
        std::printf(
            "{\"bench\": \"store_dose_insert\", \"journal\": \"wal\", \"dir\": \"%s\",\n"
            " \"synchronous_full\": %s,\n \"synchronous_normal\": %s}\n",
            dir.string().c_str(), obj(full).c_str(), obj(normal).c_str());
        return 0;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "bench_store: %s\n", e.what());
        return 1;
    }
}
