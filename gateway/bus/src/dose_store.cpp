// DoseStore: JSON-lines journal of the bridge's doses, appended with fdatasync, compacted atomically at open.
#include "feeder/bus/dose_store.hpp"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <stdexcept>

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
                        {"cancel", r.cancel}};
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

DoseRecord from_json(const nlohmann::json& j) {
    DoseRecord r;
    r.line = j.at("line").get<std::string>();
    r.unit = j.at("unit").get<int>();
    r.dose_id = j.at("dose_id").get<uint32_t>();
    r.target_mg = j.at("target_mg").get<int32_t>();
    r.controller = j.at("controller").get<uint16_t>();
    r.flags = j.at("flags").get<uint16_t>();
    r.phase = phase_from(j.at("phase").get<std::string>());
    r.order = j.at("order").get<uint64_t>();
    r.seq_before = j.at("seq_before").get<uint32_t>();
    r.attempts = j.at("attempts").get<int>();
    r.cancel = j.at("cancel").get<bool>();
    if (r.phase == DosePhase::kFinal) {
        r.outcome = j.at("outcome").get<std::string>();
        r.reason = j.value("reason", "");
        r.delivered_mg = j.at("delivered_mg").get<int32_t>();
        r.status = j.at("status").get<uint16_t>();
        r.fault = j.at("fault").get<uint16_t>();
        r.cycles = j.at("cycles").get<uint16_t>();
        r.used_controller = j.at("used_controller").get<uint16_t>();
        r.journal_sequence = j.at("journal_sequence").get<uint32_t>();
        r.start_s = j.at("start_s").get<uint32_t>();
        r.duration_ds = j.at("duration_ds").get<uint32_t>();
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
    lock_fd_ = ::open((dir_ / "bridge.lock").c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    if (lock_fd_ < 0 || ::flock(lock_fd_, LOCK_EX | LOCK_NB) != 0) {
        const std::string e = std::strerror(errno);
        if (lock_fd_ >= 0) ::close(lock_fd_);
        throw std::runtime_error("state dir " + dir_.string() + " is in use by another bridge (" + e + ")");
    }
    load();
    compact();
    fd_ = ::open(file_.c_str(), O_WRONLY | O_APPEND | O_CREAT | O_CLOEXEC, 0644);
    if (fd_ < 0) throw std::runtime_error("cannot open " + file_.string() + ": " + std::strerror(errno));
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
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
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
