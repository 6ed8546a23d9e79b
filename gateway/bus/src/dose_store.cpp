// DoseStore: JSON-lines journal of the bridge's doses, appended with fdatasync, compacted atomically at open.
#include "feeder/bus/dose_store.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <type_traits>

#include <nlohmann/json.hpp>

namespace feeder::bus {

const char* to_string(DosePhase p) {
    switch (p) {
        case DosePhase::kPending: return "pending";
        case DosePhase::kSent: return "sent";
        case DosePhase::kFinal: return "final";
    }
    return "?";
}

namespace {
// The state files are the bridge's alone (issue 17): 0600 whatever the umask it was started with.
constexpr mode_t kPrivate = 0600;

DosePhase phase_from(const std::string& s) {
    if (s == "pending") return DosePhase::kPending;
    if (s == "sent") return DosePhase::kSent;
    if (s == "final") return DosePhase::kFinal;
    throw std::runtime_error("unknown phase " + s);
}

nlohmann::json to_json(const DoseRecord& r) {
    nlohmann::json j = {{"line", r.line},
                        {"unit", r.unit},
                        {"dose_id", r.dose_id},
                        {"target_mg", r.target_mg},
                        {"controller", r.controller},
                        {"flags", r.flags},
                        {"phase", to_string(r.phase)},
                        {"order", r.order},
                        {"seq_before", r.seq_before},
                        {"attempts", r.attempts},
                        {"cancel", r.cancel},
                        {"by_line", r.by_line}};
    if (r.phase == DosePhase::kFinal) {
        j["outcome"] = r.outcome;
        j["reason"] = r.reason;
        j["delivered_mg"] = r.delivered_mg;
        j["status"] = r.status;
        j["fault"] = r.fault;
        j["cycles"] = r.cycles;
        j["used_controller"] = r.used_controller;
        j["journal_sequence"] = r.journal_sequence;
        j["start_s"] = r.start_s;
        j["duration_ds"] = r.duration_ds;
    }
    return j;
}

// An integer field of a record, in T's range. nlohmann's get<T>() casts a float or an out-of-range integer
// without a word (1e300 into int is undefined behaviour; -1 into uint32_t wraps), and a record read wrong could
// send a dose twice: any other number is an error, and the line counts as unreadable.
template <class T>
T integer(const nlohmann::json& j, const char* key) {
    const nlohmann::json& v = j.at(key);
    if (v.is_number_unsigned()) {
        const auto u = v.get<std::uint64_t>();
        if (u <= static_cast<std::uint64_t>(std::numeric_limits<T>::max())) return static_cast<T>(u);
    } else if (v.is_number_integer()) {
        const auto i = v.get<std::int64_t>();
        if (std::is_signed_v<T> && i >= static_cast<std::int64_t>(std::numeric_limits<T>::min()) &&
            i <= static_cast<std::int64_t>(std::numeric_limits<T>::max()))
            return static_cast<T>(i);
    }
    throw std::runtime_error(std::string("field ") + key + ": not an integer in range: " + v.dump());
}

DoseRecord from_json(const nlohmann::json& j) {
    DoseRecord r;
    r.line = j.at("line").get<std::string>();
    r.unit = integer<int>(j, "unit");
    r.dose_id = integer<uint32_t>(j, "dose_id");
    r.target_mg = integer<int32_t>(j, "target_mg");
    r.controller = integer<uint16_t>(j, "controller");
    r.flags = integer<uint16_t>(j, "flags");
    r.phase = phase_from(j.at("phase").get<std::string>());
    r.order = integer<uint64_t>(j, "order");
    r.seq_before = integer<uint32_t>(j, "seq_before");
    r.attempts = integer<int>(j, "attempts");
    r.cancel = j.at("cancel").get<bool>();
    r.by_line = j.value("by_line", false);  // absent in records written before issue 20
    if (r.phase == DosePhase::kFinal) {
        r.outcome = j.at("outcome").get<std::string>();
        r.reason = j.value("reason", "");
        r.delivered_mg = integer<int32_t>(j, "delivered_mg");
        r.status = integer<uint16_t>(j, "status");
        r.fault = integer<uint16_t>(j, "fault");
        r.cycles = integer<uint16_t>(j, "cycles");
        r.used_controller = integer<uint16_t>(j, "used_controller");
        r.journal_sequence = integer<uint32_t>(j, "journal_sequence");
        r.start_s = integer<uint32_t>(j, "start_s");
        r.duration_ds = integer<uint32_t>(j, "duration_ds");
    }
    return r;
}

void write_all(int fd, const std::string& s, const std::string& what) {
    size_t off = 0;
    while (off < s.size()) {
        const ssize_t n = ::write(fd, s.data() + off, s.size() - off);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) throw std::runtime_error(what + ": " + std::strerror(errno));
        off += static_cast<size_t>(n);
    }
}

void fsync_dir(const std::filesystem::path& dir) {
    const int d = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
    if (d >= 0) {
        (void)::fsync(d);
        ::close(d);
    }
}
}  // namespace

DoseStore::DoseStore(const std::filesystem::path& dir) : dir_(dir), file_(dir / "doses.jsonl") {
    std::filesystem::create_directories(dir_);
    lock_fd_ = ::open((dir_ / "bridge.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, kPrivate);
    if (lock_fd_ < 0 || ::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
        const std::string e = std::strerror(errno);
        if (lock_fd_ >= 0) ::close(lock_fd_);
        throw std::runtime_error("state dir " + dir_.string() + " is in use by another bridge (" + e + ")");
    }
    // A constructor that throws runs no destructor: the lock (and its fd) must be let go here, or a caller
    // that reports the error and retries (or a test opening the directory again) finds it "in use".
    try {
        load();
        compact();
        fd_ = ::open(file_.c_str(), O_WRONLY | O_APPEND | O_CREAT | O_CLOEXEC, kPrivate);
        if (fd_ < 0) throw std::runtime_error("cannot open " + file_.string() + ": " + std::strerror(errno));
    } catch (...) {
        ::close(lock_fd_);
        throw;
    }
}

DoseStore::~DoseStore() {
    if (fd_ >= 0) ::close(fd_);
    if (lock_fd_ >= 0) ::close(lock_fd_);  // releases the flock
}

void DoseStore::load() {
    std::ifstream in(file_);
    if (!in) return;
    std::string line;
    size_t n = 0, bad = 0;
    while (std::getline(in, line)) {
        ++n;
        if (line.empty()) continue;
        try {
            DoseRecord r = from_json(nlohmann::json::parse(line));
            next_order_ = std::max(next_order_, r.order + 1);
            Key k{r.line, r.unit, r.dose_id};
            // a final record is never replaced by an older phase (defensive: appends are ordered)
            auto it = records_.find(k);
            if (it != records_.end() && it->second.phase == DosePhase::kFinal) continue;
            records_[k] = std::move(r);
        } catch (const std::exception&) {
            // only a crash in the middle of an append leaves a bad line, and then it is the last
            // one: its record was not acknowledged to anyone, so dropping it is correct
            ++bad;
        }
    }
    (void)n;
    if (bad > 1) throw std::runtime_error(file_.string() + ": " + std::to_string(bad) + " unreadable lines");
}

void DoseStore::compact() {
    // rewrite with one line per dose: tmp, fsync, rename, fsync dir, so a crash leaves old or new
    const auto tmp = dir_ / "doses.jsonl.tmp";
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, kPrivate);
    if (fd < 0) throw std::runtime_error("cannot write " + tmp.string() + ": " + std::strerror(errno));
    std::vector<const DoseRecord*> v;
    for (const auto& [k, r] : records_) v.push_back(&r);
    std::sort(v.begin(), v.end(), [](auto* a, auto* b) { return a->order < b->order; });
    std::string s;
    for (const DoseRecord* r : v) s += to_json(*r).dump() + "\n";
    write_all(fd, s, tmp.string());
    if (::fsync(fd) != 0) {
        ::close(fd);
        throw std::runtime_error("fsync " + tmp.string() + ": " + std::strerror(errno));
    }
    ::close(fd);
    std::filesystem::rename(tmp, file_);
    fsync_dir(dir_);
}

void DoseStore::append_line(const std::string& s) {
    write_all(fd_, s, file_.string());
    if (::fdatasync(fd_) != 0) throw std::runtime_error("fdatasync " + file_.string() + ": " + std::strerror(errno));
}

void DoseStore::put(const DoseRecord& r) {
    std::lock_guard<std::mutex> g(mu_);
    append_line(to_json(r).dump() + "\n");
    records_[Key{r.line, r.unit, r.dose_id}] = r;
}

std::optional<DoseRecord> DoseStore::get(const std::string& line, int unit, uint32_t dose_id) const {
    std::lock_guard<std::mutex> g(mu_);
    auto it = records_.find(Key{line, unit, dose_id});
    if (it == records_.end()) return std::nullopt;
    return it->second;
}

std::vector<DoseRecord> DoseStore::all() const {
    std::lock_guard<std::mutex> g(mu_);
    std::vector<DoseRecord> v;
    for (const auto& [k, r] : records_) v.push_back(r);
    std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) { return a.order < b.order; });
    return v;
}

uint64_t DoseStore::next_order() {
    std::lock_guard<std::mutex> g(mu_);
    return next_order_++;
}

}  // namespace feeder::bus
