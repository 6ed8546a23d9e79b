// Firmware updates over the line (issue 18 item 3): the image check, the client that pushes an image to one unit through
// the register tunnel, and the roll-out job that updates a farm's units one at a time around their meals.
//
// FirmwareRollouts is one component with its own lock and its own thread: the API calls upload, create, get and
// cancel (validated, then kept in the store: migration 12); the thread runs the active roll-out one unit at a time,
// rewriting its state in the store after every step, so a restarted gateway resumes it where it stood (the unit
// resumes the transfer at the block it reports in ups_next_block). It calls the other components only through its
// hooks, with its lock released.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "feeder/bus/register_port.hpp"
#include "feeder/farm/farm.hpp"
#include "feeder/service/farm_clock.hpp"
#include "feeder/store/store.hpp"

namespace feeder::service {

// ---- the image ----------------------------------------------------------------------------------
struct FirmwareImage {
    std::string id;  // "fw-<major>.<minor>.<patch>-<crc32 hex>": the same bytes are the same resource
    std::vector<std::uint8_t> bytes;
    std::uint32_t image_crc32 = 0;  // of the whole file: what begin and commit send
    std::uint32_t schema_hash = 0;
    std::uint8_t major = 0, minor = 0, patch = 0, hw_revision = 0;
    std::string version() const;
    std::uint16_t blocks() const { return static_cast<std::uint16_t>((bytes.size() + 63) / 64); }
};
// Checks an uploaded file as scripts/fw_image.py --check does (magic, format, sizes, header and body CRC-32s), and
// that it was built for this gateway's register map (the generated schema hash) and carries a version. Throws
// api::ApiError 400 (422 for a schema of another register map) saying what is wrong and what to do.
FirmwareImage check_firmware_image(const std::string& bytes);
nlohmann::json image_json(const FirmwareImage& img, const std::string& by, std::int64_t uploaded_at_ms);

// ---- the client: one unit ------------------------------------------------------------------------
struct PushOptions {
    std::chrono::milliseconds call_timeout{2000};  // one tunnelled request (the bridge waits >= 300 ms for a block)
    // link trouble (no bridge, timeouts: a bridge killed and restarted) tolerated this long in a row
    std::chrono::milliseconds link_patience{45000};
    std::chrono::milliseconds reset_wait{20000};  // for the unit to come back after enter_update / run_application
    // Whether the unit's open transfer may be resumed. The unit keeps a transfer whose begin (size, whole-image
    // CRC-32, schema hash) equals the new one, and that CRC is blind to the header's fields: the header's own
    // CRC-32 follows them, so they cancel out of a CRC over the whole image. Two images that differ only in the
    // header (a version stamped on the same body) look like one transfer. So a transfer is resumed only when
    // this caller knows it began it with this image; otherwise a begin nothing can match comes first and the
    // transfer starts at block 0.
    bool may_resume = true;
};
struct PushProgress {
    std::uint16_t next_block = 0, total_blocks = 0;
    std::optional<std::uint16_t> resumed_from;  // the unit's ups_next_block when the transfer began (> 0: resumed)
    std::string step;                           // "enter_update", "transfer", "commit", "verify"
};
struct PushResult {
    enum class Outcome { kUpdated, kRefusedBusy, kFailed, kCancelled } outcome = Outcome::kFailed;
    std::string error;  // why (kFailed, kRefusedBusy)
    std::uint16_t resumed_from = 0;
    std::uint32_t blocks_sent = 0, retries = 0;
    double transfer_s = 0;  // begin .. commit, real time
    std::string version_after;
};
// Pushes `img` to (bus, unit): enter_update (exception 06: refused, a dose runs), begin (the unit keeps the progress
// of the same begin), the blocks from the unit's ups_next_block in order (re-read after every failed write), commit,
// run_application, then identify must report the image's version out of update mode. Blocking; `progress` is called
// at every step and every 16 blocks; `cancelled` is looked at between blocks.
PushResult push_image(bus::RegisterPort& port, const std::string& bus, int unit, const FirmwareImage& img,
                      const PushOptions& o, const std::function<void(const PushProgress&)>& progress,
                      const std::function<bool()>& cancelled);

// ---- the roll-out job ----------------------------------------------------------------------------
struct RolloutHooks {
    std::function<bus::RegisterPort*()> port;                 // nullptr: no tunnel (yet)
    std::function<std::shared_ptr<const farm::Farm>()> farm;  // the current model
    // Why the pond may not lose a unit for the next `window_ms` of farm time (a meal running, or one due before the
    // transfer would end), or nullopt when it may.
    std::function<std::optional<std::string>(const std::string& pond, std::int64_t window_ms)> meal_conflict;
    std::function<void(const std::string& path, const std::string& summary)> audit;  // the job's own audit rows
    std::function<void(const std::string& text, bool warning)> event;
};
struct RolloutOptions {
    PushOptions push;
    std::chrono::milliseconds retry_refused{5000};  // a unit that refused (a dose ran) is tried again this much later
    double first_block_s = 0.1;                     // the transfer time's estimate per block until one was measured
    double overhead_s = 10;                         // enter_update, resets and verification around the blocks
};

class FirmwareRollouts {
public:
    FirmwareRollouts(store::Store& store, FarmClock clock, RolloutHooks hooks, RolloutOptions o = {});
    ~FirmwareRollouts();  // stops the thread (an active roll-out stays active in the store: the next run resumes it)
    FirmwareRollouts(const FirmwareRollouts&) = delete;
    FirmwareRollouts& operator=(const FirmwareRollouts&) = delete;

    void start();  // the thread, resuming the active roll-out the store holds

    // POST /firmware: {image: FirmwareImage, created: bool} (false: the same image was uploaded before)
    nlohmann::json upload(const std::string& bytes, const std::string& by);
    nlohmann::json list_images() const;  // {items: [FirmwareImage]}
    // POST /firmware/rollouts {image, dispensers?}: 404 unknown image or dispenser, 409 while another runs
    nlohmann::json create(const nlohmann::json& body, const std::string& by);
    nlohmann::json get(std::int64_t id) const;
    nlohmann::json list() const;
    nlohmann::json cancel(std::int64_t id, const std::string& by);
    // The dispenser is being updated now (the scheduler leaves it out; the unit refuses doses anyway).
    bool updating(const std::string& dispenser) const;

private:
    void run();
    bool step();  // one unit's turn of the active roll-out; false when there was nothing to do
    void save(const nlohmann::json& r, bool active);
    std::optional<FirmwareImage> load_image(const std::string& id) const;

    store::Store& store_;
    FarmClock clock_;
    RolloutHooks hooks_;
    RolloutOptions opt_;
    mutable std::mutex mu_;
    std::condition_variable cv_;
    std::optional<nlohmann::json> active_;  // under mu_: the running roll-out's state
    std::string updating_;                  // under mu_: the dispenser being pushed
    bool cancel_ = false;                   // under mu_
    bool stop_ = false;                     // under mu_
    double s_per_block_ = 0;                // thread only: measured
    std::thread thread_;
};

}  // namespace feeder::service
