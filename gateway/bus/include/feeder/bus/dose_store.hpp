// Durable record of every commanded dose (append-only JSON lines, fsync'd): the bridge's memory across restarts.
#pragma once
#include <cstdint>
#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

namespace feeder::bus {

// pending: accepted by the bridge, never written to the unit;
// sent: about to be / was written (its outcome on the unit is unknown until reconciled);
// final: the outcome is known and was (or is being) reported, once.
enum class DosePhase { kPending, kSent, kFinal };
const char* to_string(DosePhase p);

struct DoseRecord {
    std::string line;
    int unit = 0;
    uint32_t dose_id = 0;
    int32_t target_mg = 0;
    uint16_t controller = 1;
    uint16_t flags = 0;
    DosePhase phase = DosePhase::kPending;
    uint64_t order = 0;       // submission order, kept so a restart resumes in the same order
    uint32_t seq_before = 0;  // unit's journal sequence read just before the last send
    int attempts = 0;         // writes of the command (re-sends keep the same id)
    bool cancel = false;      // stop-all came: never (re)send it
    bool by_line = false;     // started by the bridge from its held meal plan (the gateway was away)
    // final only
    std::string outcome;  // delivered, aborted, failed (unit's journal) / rejected, cancelled, unknown (bridge)
    std::string reason;   // why, for rejected / cancelled / unknown
    int32_t delivered_mg = 0;
    uint16_t status = 0, fault = 0, cycles = 0, used_controller = 0;
    uint32_t journal_sequence = 0, start_s = 0, duration_ds = 0;
};

// One file per state directory, guarded by an flock so two bridges cannot share it.
// put() appends the record and fdatasync()s before returning: a record put is a record kept.
// The latest record of a (line, unit, dose_id) wins; load() drops a torn last line.
class DoseStore {
public:
    explicit DoseStore(const std::filesystem::path& dir);  // throws std::runtime_error
    ~DoseStore();
    DoseStore(const DoseStore&) = delete;
    DoseStore& operator=(const DoseStore&) = delete;

    void put(const DoseRecord& r);
    std::optional<DoseRecord> get(const std::string& line, int unit, uint32_t dose_id) const;
    std::vector<DoseRecord> all() const;  // by order
    uint64_t next_order();
    const std::filesystem::path& file() const { return file_; }

private:
    using Key = std::tuple<std::string, int, uint32_t>;
    void load();
    void compact();
    void append_line(const std::string& s);

    std::filesystem::path dir_, file_;
    int fd_ = -1, lock_fd_ = -1;
    mutable std::mutex mu_;
    std::map<Key, DoseRecord> records_;
    uint64_t next_order_ = 1;
};

}  // namespace feeder::bus
