// libFuzzer target: the input is the bridge's doses.jsonl; DoseStore loads it, and what it kept must survive its own compaction.
//
// DoseStore's promise: the file is its own (JSON lines, one record per put, only the last line torn by a crash);
// anything else is refused with std::runtime_error, never undefined behaviour. What it loads it compacts and
// rewrites, so opening the rewritten file again must give the same records in the same order.
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "feeder/bus/dose_store.hpp"

#define CHECK(c)                                                                                \
    do {                                                                                        \
        if (!(c)) {                                                                             \
            fprintf(stderr, "fuzz_dose_store: invariant failed: %s (line %d)\n", #c, __LINE__); \
            abort();                                                                            \
        }                                                                                       \
    } while (0)

namespace {

using feeder::bus::DoseRecord;
using feeder::bus::DoseStore;

bool same(const DoseRecord& a, const DoseRecord& b) {
    return a.line == b.line && a.unit == b.unit && a.dose_id == b.dose_id && a.target_mg == b.target_mg &&
           a.controller == b.controller && a.flags == b.flags && a.phase == b.phase && a.order == b.order &&
           a.seq_before == b.seq_before && a.attempts == b.attempts && a.cancel == b.cancel && a.outcome == b.outcome &&
           a.reason == b.reason && a.delivered_mg == b.delivered_mg && a.status == b.status && a.fault == b.fault &&
           a.cycles == b.cycles && a.used_controller == b.used_controller && a.journal_sequence == b.journal_sequence &&
           a.start_s == b.start_s && a.duration_ds == b.duration_ds;
}

// A state directory on tmpfs when there is one: DoseStore fsyncs every rewrite.
const std::filesystem::path& state_dir() {
    static const std::filesystem::path dir = [] {
        std::filesystem::path base = std::filesystem::exists("/dev/shm") ? "/dev/shm" : "/tmp";
        std::filesystem::path d = base / ("fuzz-dose-store-" + std::to_string(getpid()));
        std::filesystem::create_directories(d);
        return d;
    }();
    return dir;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const auto& dir = state_dir();
    {
        std::ofstream f(dir / "doses.jsonl", std::ios::binary | std::ios::trunc);
        f.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(size));
    }
    std::vector<DoseRecord> first;
    try {
        DoseStore s(dir);
        first = s.all();
        for (std::size_t i = 1; i < first.size(); ++i) CHECK(first[i - 1].order <= first[i].order);
        for (const DoseRecord& r : first) CHECK(s.get(r.line, r.unit, r.dose_id).has_value());
    } catch (const std::runtime_error&) {
        return 0;  // refused with a reason: the bridge stops and says which file
    }
    DoseStore again(dir);  // its own compacted file: must load, whole
    const std::vector<DoseRecord> second = again.all();
    CHECK(second.size() == first.size());
    for (std::size_t i = 0; i < first.size(); ++i) CHECK(same(first[i], second[i]));
    return 0;
}
