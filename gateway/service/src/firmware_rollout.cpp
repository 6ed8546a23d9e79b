// Firmware updates over the line: the image check, push_image (one unit through the register tunnel) and the roll-out job.
#include "feeder/service/firmware_rollout.hpp"

#include <spdlog/spdlog.h>

#include <cstdio>
#include <cstring>

#include "feeder/api/service.hpp"
#include "feeder/boot/update.hpp"
#include "feeder/proto/codec.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::service {

using api::ApiError;
using nlohmann::json;
namespace p = feeder::proto;
namespace boot = feeder::boot;
using Clock = std::chrono::steady_clock;

namespace {

std::string hex32(std::uint32_t v) {
    char b[16];
    std::snprintf(b, sizeof b, "0x%08X", v);
    return b;
}

std::string to_hex(const std::vector<std::uint8_t>& b) {
    static const char* d = "0123456789abcdef";
    std::string s;
    s.reserve(b.size() * 2);
    for (std::uint8_t x : b) {
        s.push_back(d[x >> 4]);
        s.push_back(d[x & 15]);
    }
    return s;
}

std::vector<std::uint8_t> from_hex(const std::string& s) {
    const auto v = [](char c) { return c <= '9' ? c - '0' : c - 'a' + 10; };
    std::vector<std::uint8_t> b(s.size() / 2);
    for (std::size_t i = 0; i < b.size(); ++i) b[i] = static_cast<std::uint8_t>(v(s[2 * i]) << 4 | v(s[2 * i + 1]));
    return b;
}

ApiError bad_image(const std::string& detail) { return ApiError(400, "Invalid firmware image", detail, ""); }

}  // namespace

std::string FirmwareImage::version() const {
    return std::to_string(major) + "." + std::to_string(minor) + "." + std::to_string(patch);
}

FirmwareImage check_firmware_image(const std::string& bytes) {
    const char* make = " (make it with scripts/fw_image.py from the linked feeder-fw-app.bin)";
    if (bytes.size() < boot::kHeaderBytes + 8)
        throw bad_image("the body has " + std::to_string(bytes.size()) +
                        " bytes; an application image has a 256 B header and at least its vectors (264 B)" + make);
    if (bytes.size() > boot::kAppSlotBytes)
        throw bad_image("the image has " + std::to_string(bytes.size()) + " bytes; the application slot holds " +
                        std::to_string(boot::kAppSlotBytes) + " B");
    boot::AppHeader h;
    std::memcpy(&h, bytes.data(), sizeof h);
    if (h.magic != boot::kAppMagic)
        throw bad_image("no application header: the first 4 bytes are not \"FDAP\"" + std::string(make));
    if (h.format != boot::kHeaderFormat || h.header_bytes != boot::kHeaderBytes)
        throw bad_image("header format " + std::to_string(h.format) + " with " + std::to_string(h.header_bytes) +
                        " B; this gateway knows format 1 with 256 B");
    if (boot::header_crc(h) != h.header_crc32)
        throw bad_image("the header's CRC-32 does not match its fields" + std::string(make));
    if (h.image_bytes != bytes.size())
        throw bad_image("the header says " + std::to_string(h.image_bytes) + " B, the body has " +
                        std::to_string(bytes.size()) + " B: upload the whole file");
    const auto* data = reinterpret_cast<const std::uint8_t*>(bytes.data());
    if (boot::crc32(0, data + boot::kHeaderBytes, h.image_bytes - boot::kHeaderBytes) != h.body_crc32)
        throw bad_image("the body's CRC-32 does not match the header's: the file is damaged or truncated");
    if (h.schema_hash != p::kSchemaHash)
        throw ApiError(422, "Firmware for another register map",
                       "the image was built for register map schema " + hex32(h.schema_hash) +
                           ", this gateway speaks " + hex32(p::kSchemaHash) +
                           ": build the firmware and the gateway from the same "
                           "protocol/feeder-registers.json");
    if (h.fw_major == 0 && h.fw_minor == 0 && h.fw_patch == 0)
        throw bad_image("the header carries version 0.0.0: set the application's version (kImageVersion)");
    FirmwareImage img;
    img.bytes.assign(data, data + bytes.size());
    img.image_crc32 = boot::crc32(0, data, static_cast<std::uint32_t>(bytes.size()));
    img.schema_hash = h.schema_hash;
    img.major = h.fw_major;
    img.minor = h.fw_minor;
    img.patch = h.fw_patch;
    img.hw_revision = h.hw_revision;
    char id[48];
    std::snprintf(id, sizeof id, "fw-%s-%08x", img.version().c_str(), img.image_crc32);
    img.id = id;
    return img;
}

json image_json(const FirmwareImage& img, const std::string& by, std::int64_t uploaded_at_ms) {
    return {{"id", img.id},
            {"version", img.version()},
            {"image_bytes", img.bytes.size()},
            {"blocks", img.blocks()},
            {"image_crc32", hex32(img.image_crc32)},
            {"schema_hash", hex32(img.schema_hash)},
            {"hw_revision", img.hw_revision},
            {"uploaded_by", by},
            {"uploaded_at", time::format_utc_ms(uploaded_at_ms)}};
}

// ---------------------------------------------------------------------------------------------- push_image

namespace {

struct Unit {
    bus::RegisterPort& port;
    const std::string& bus;
    int unit;
    const PushOptions& o;
    std::uint32_t retries = 0;

    bus::RegisterReply write(std::uint16_t addr, const std::vector<std::uint16_t>& w) {
        return w.size() == 1 && addr == p::kRegUpcCommand ? port.write_single(bus, unit, addr, w[0], o.call_timeout)
                                                          : port.write_multiple(bus, unit, addr, w, o.call_timeout);
    }
    std::optional<p::UpdateStatus> status() {
        const bus::RegisterReply r = port.read_holding(
            bus, unit, p::kUpdateStatusAddress, static_cast<std::uint16_t>(p::kUpdateStatusWords), o.call_timeout);
        p::UpdateStatus s;
        if (!bus::ok(r) || !p::decode_update_status(r.words.data(), r.count, s)) return std::nullopt;
        return s;
    }
    std::optional<p::Identify> identify() {
        const bus::RegisterReply r = port.read_input(bus, unit, p::kIdentifyAddress,
                                                     static_cast<std::uint16_t>(p::kIdentifyWords), o.call_timeout);
        p::Identify id;
        if (!bus::ok(r) || !p::decode_identify(r.words.data(), r.count, id)) return std::nullopt;
        return id;
    }
    // Waits for the unit's update_status to say `mode` (a reset in between: the bridge may call it offline a while).
    std::optional<p::UpdateStatus> wait_mode(std::uint16_t mode, std::chrono::milliseconds within) {
        for (const auto until = Clock::now() + within; Clock::now() < until;) {
            if (auto s = status(); s && s->mode == mode) return s;
            std::this_thread::sleep_for(std::chrono::milliseconds(200));
        }
        return std::nullopt;
    }
};

bool link_trouble(const bus::RegisterReply& r) {
    return r.status == bus::register_status::kTimeout || r.status == bus::register_status::kOffline ||
           r.status == bus::register_status::kBusy;
}

std::vector<std::uint16_t> block_words(const FirmwareImage& img, std::uint16_t k) {
    std::vector<std::uint16_t> w{k};
    for (std::size_t i = 0; i < 32; ++i) {
        const std::size_t at = k * 64u + 2 * i;
        const std::uint8_t hi = at < img.bytes.size() ? img.bytes[at] : 0xFF;
        const std::uint8_t lo = at + 1 < img.bytes.size() ? img.bytes[at + 1] : 0xFF;
        w.push_back(static_cast<std::uint16_t>(hi << 8 | lo));
    }
    return w;
}

}  // namespace

PushResult push_image(bus::RegisterPort& port, const std::string& bus, int unit, const FirmwareImage& img,
                      const PushOptions& o, const std::function<void(const PushProgress&)>& progress,
                      const std::function<bool()>& cancelled) {
    PushResult res;
    Unit u{port, bus, unit, o};
    PushProgress pr;
    pr.total_blocks = img.blocks();
    const auto fail = [&](const std::string& why) {
        res.outcome = PushResult::Outcome::kFailed;
        res.error = why;
        res.retries = u.retries;
        return res;
    };
    // Retries a request through link trouble (a bridge restarting, a lost frame) for link_patience; a refusal
    // by the unit comes back at once.
    const auto patient = [&](const std::function<bus::RegisterReply()>& f) {
        bus::RegisterReply r = f();
        for (const auto until = Clock::now() + o.link_patience; link_trouble(r) && Clock::now() < until;) {
            ++u.retries;
            std::this_thread::sleep_for(std::chrono::milliseconds(250));
            r = f();
        }
        return r;
    };

    // 1. into update mode (the application refuses with exception 06 while a dose, a recording or a profile runs)
    pr.step = "enter_update";
    progress(pr);
    std::optional<p::UpdateStatus> st = u.status();
    if (!st || st->mode != p::update_mode::kBootloader) {
        const bus::RegisterReply r =
            patient([&] { return u.write(p::kRegUpcCommand, {p::update_command::kEnterUpdate}); });
        if (r.status == bus::register_status::kException && r.exception_code == 6) {
            res.outcome = PushResult::Outcome::kRefusedBusy;
            res.error = "the unit refused enter_update (exception 06): a dose, a recording or a profile runs";
            return res;
        }
        if (!bus::ok(r)) return fail("enter_update: " + bus::describe(r));
        st = u.wait_mode(p::update_mode::kBootloader, o.reset_wait);
        if (!st)
            return fail("the unit did not come back in update mode within " +
                        std::to_string(o.reset_wait.count() / 1000) + " s of enter_update");
    }

    // 2. begin: the same begin as the unit's open transfer keeps its progress
    const auto t0 = Clock::now();
    const std::uint32_t n = static_cast<std::uint32_t>(img.bytes.size()), c = img.image_crc32;
    const std::vector<std::uint16_t> begin{static_cast<std::uint16_t>(n >> 16),
                                           static_cast<std::uint16_t>(n),
                                           static_cast<std::uint16_t>(c >> 16),
                                           static_cast<std::uint16_t>(c),
                                           static_cast<std::uint16_t>(img.schema_hash >> 16),
                                           static_cast<std::uint16_t>(img.schema_hash),
                                           p::update_begin_key::kBegin};
    if (!o.may_resume) {
        // a begin nothing on the unit can match (the CRC inverted): the unit drops what it holds and opens a
        // transfer of its own, which the real begin then replaces
        std::vector<std::uint16_t> fresh = begin;
        fresh[2] = static_cast<std::uint16_t>(~fresh[2]);
        fresh[3] = static_cast<std::uint16_t>(~fresh[3]);
        const bus::RegisterReply f = patient([&] { return u.write(p::kRegUpbImageBytes, fresh); });
        if (!bus::ok(f)) return fail("begin (a fresh transfer): " + bus::describe(f));
    }
    bus::RegisterReply r = patient([&] { return u.write(p::kRegUpbImageBytes, begin); });
    if (!bus::ok(r)) return fail("begin: " + bus::describe(r));
    st = u.status();
    for (const auto until = Clock::now() + o.link_patience; !st && Clock::now() < until; st = u.status()) ++u.retries;
    if (!st) return fail("update_status unreadable after begin");
    std::uint16_t next = st->next_block;
    res.resumed_from = next;
    pr.resumed_from = next;
    pr.step = "transfer";
    pr.next_block = next;
    progress(pr);

    // 3. the blocks, in order from where the unit stands; after a failed write the unit says where to go on
    while (next < img.blocks()) {
        if (cancelled()) {
            res.outcome = PushResult::Outcome::kCancelled;
            res.error = "cancelled at block " + std::to_string(next) + " (the unit waits in update mode)";
            return res;
        }
        r = u.write(p::kRegUpkNumber, block_words(img, next));
        if (bus::ok(r)) {
            ++next;
            ++res.blocks_sent;
            if (next % 16 == 0 || next == img.blocks()) {
                pr.next_block = next;
                progress(pr);
            }
            continue;
        }
        ++u.retries;
        if (!link_trouble(r) &&
            !(r.status == bus::register_status::kException && (r.exception_code == 3 || r.exception_code == 4)))
            return fail("block " + std::to_string(next) + ": " + bus::describe(r));
        std::optional<p::UpdateStatus> s;
        for (const auto until = Clock::now() + o.link_patience; !s && Clock::now() < until;) {
            s = u.status();
            if (!s) std::this_thread::sleep_for(std::chrono::milliseconds(250));
        }
        if (!s) return fail("block " + std::to_string(next) + ": the unit is unreachable (" + bus::describe(r) + ")");
        if (s->total_blocks == 0 || s->image_crc32 != img.image_crc32) {
            // the unit lost the transfer (another begin, a cut while the magic was programmed): begin again
            r = patient([&] { return u.write(p::kRegUpbImageBytes, begin); });
            if (!bus::ok(r)) return fail("begin again: " + bus::describe(r));
            s = u.status();
            if (!s) return fail("update_status unreadable after begin");
        }
        if (r.status == bus::register_status::kException && s->status != p::update_status::kOutOfOrder &&
            s->status != p::update_status::kFlashError && s->status != p::update_status::kOk)
            return fail("block " + std::to_string(next) +
                        " refused: " + (p::update_status::name(s->status) ? p::update_status::name(s->status) : "?"));
        next = s->next_block;
    }

    // 4. commit: the unit checks the image in flash, then makes it bootable
    pr.step = "commit";
    progress(pr);
    r = patient([&] {
        return u.write(p::kRegUpmImageCrc32, {static_cast<std::uint16_t>(c >> 16), static_cast<std::uint16_t>(c),
                                              p::update_commit_key::kCommit});
    });
    if (!bus::ok(r)) {
        const auto s = u.status();
        return fail("commit: " + bus::describe(r) +
                    (s && p::update_status::name(s->status)
                         ? std::string(" (") + p::update_status::name(s->status) + ")"
                         : std::string()));
    }
    res.transfer_s = std::chrono::duration<double>(Clock::now() - t0).count();

    // 5. run it, and verify from identify out of update mode
    pr.step = "verify";
    progress(pr);
    (void)u.write(p::kRegUpcCommand, {p::update_command::kRunApplication});  // the reply may be lost in the reset
    if (!u.wait_mode(p::update_mode::kApplication, o.reset_wait))
        return fail("the unit did not start the application within " + std::to_string(o.reset_wait.count() / 1000) +
                    " s of run_application");
    std::optional<p::Identify> id;
    for (const auto until = Clock::now() + o.reset_wait; !id && Clock::now() < until;) {
        id = u.identify();
        if (!id) std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    if (!id) return fail("identify unreadable after the update");
    res.version_after =
        std::to_string(id->fw_major) + "." + std::to_string(id->fw_minor) + "." + std::to_string(id->fw_patch);
    if (id->fw_major != img.major || id->fw_minor != img.minor || id->fw_patch != img.patch)
        return fail("identify reports " + res.version_after + " after the update, not " + img.version());
    if (id->schema_hash != img.schema_hash) return fail("identify reports schema " + hex32(id->schema_hash));
    res.outcome = PushResult::Outcome::kUpdated;
    res.retries = u.retries;
    return res;
}

// ---------------------------------------------------------------------------------------------- FirmwareRollouts

FirmwareRollouts::FirmwareRollouts(store::Store& store, FarmClock clock, RolloutHooks hooks, RolloutOptions o)
    : store_(store), clock_(std::move(clock)), hooks_(std::move(hooks)), opt_(o) {}

FirmwareRollouts::~FirmwareRollouts() {
    {
        std::lock_guard<std::mutex> g(mu_);
        stop_ = true;
    }
    cv_.notify_all();
    if (thread_.joinable()) thread_.join();
}

void FirmwareRollouts::start() {
    for (const std::string& s : store_.list_rollouts(true)) {
        json r = json::parse(s);
        std::lock_guard<std::mutex> g(mu_);
        if (!active_) {
            active_ = r;
            spdlog::info("firmware roll-out {} resumed after a restart", r.value("id", 0));
        }
    }
    thread_ = std::thread([this] { run(); });
}

json FirmwareRollouts::upload(const std::string& bytes, const std::string& by) {
    const FirmwareImage img = check_firmware_image(bytes);
    if (auto old = store_.get_firmware_image(img.id))
        return {{"image", json::parse(old->meta_json)}, {"created", false}};
    const std::int64_t now = clock_.now_ms();
    const json meta = image_json(img, by, now);
    store::FirmwareImageRow row{img.id, to_hex(img.bytes), meta.dump(), now};
    const bool created = store_.put_firmware_image(row);
    return {{"image", created ? meta : json::parse(store_.get_firmware_image(img.id)->meta_json)},
            {"created", created}};
}

json FirmwareRollouts::list_images() const {
    json items = json::array();
    for (const auto& r : store_.list_firmware_images()) items.push_back(json::parse(r.meta_json));
    return {{"items", items}};
}

std::optional<FirmwareImage> FirmwareRollouts::load_image(const std::string& id) const {
    const auto row = store_.get_firmware_image(id);
    if (!row) return std::nullopt;
    const std::vector<std::uint8_t> b = from_hex(row->image_hex);
    return check_firmware_image(std::string(b.begin(), b.end()));
}

json FirmwareRollouts::create(const json& body, const std::string& by) {
    if (!body.contains("image") || !body["image"].is_string())
        throw ApiError::bad_request("/image", "give the id of an uploaded image (GET /api/v1/firmware)");
    const std::string image = body["image"].get<std::string>();
    const auto img = load_image(image);
    if (!img) throw ApiError::not_found("no firmware image " + image + " (upload it with POST /api/v1/firmware)");
    const auto farm = hooks_.farm();
    std::vector<const farm::Dispenser*> chosen;
    if (body.contains("dispensers")) {
        if (!body["dispensers"].is_array() || body["dispensers"].empty())
            throw ApiError::bad_request("/dispensers", "a non-empty list of dispenser ids, or leave it out for all");
        for (std::size_t i = 0; i < body["dispensers"].size(); ++i) {
            const json& d = body["dispensers"][i];
            const std::string ptr = "/dispensers/" + std::to_string(i);
            if (!d.is_string()) throw ApiError::bad_request(ptr, "a dispenser id (a string)");
            const farm::Dispenser* found = nullptr;
            for (const auto& x : farm->dispensers)
                if (x.id == d.get<std::string>()) found = &x;
            if (found == nullptr) throw ApiError::bad_request(ptr, "no dispenser " + d.get<std::string>());
            for (const auto* c : chosen)
                if (c == found) throw ApiError::bad_request(ptr, "dispenser " + found->id + " is listed twice");
            chosen.push_back(found);
        }
    } else {
        for (const auto& x : farm->dispensers)
            if (x.enabled) chosen.push_back(&x);
        if (chosen.empty()) throw ApiError::conflict("the farm has no enabled dispenser to update");
    }
    const std::int64_t now = clock_.now_ms();
    json units = json::array();
    for (const auto* d : chosen)
        units.push_back({{"dispenser", d->id},
                         {"pond", d->pond},
                         {"zone", d->zone},
                         {"bus", d->bus},
                         {"unit_id", d->unit_id},
                         {"state", "pending"},
                         {"attempts", 0},
                         {"next_block", 0},
                         {"total_blocks", img->blocks()},
                         {"resumed_from", nullptr},
                         {"reason", ""},
                         {"version_after", nullptr},
                         {"started_at", nullptr},
                         {"finished_at", nullptr}});
    json r = {{"id", 0},
              {"image", img->id},
              {"version", img->version()},
              {"state", "running"},
              {"reason", ""},
              {"created_by", by},
              {"created_at", time::format_utc_ms(now)},
              {"finished_at", nullptr},
              {"units", units}};
    {
        std::lock_guard<std::mutex> g(mu_);
        if (active_)
            throw ApiError::conflict("roll-out " + std::to_string(active_->value("id", 0)) +
                                     " is running: cancel it or wait for its end");
        r["id"] = store_.create_rollout(r.dump(), now);
        store_.put_rollout(r["id"].get<std::int64_t>(), r.dump(), true, now);
        active_ = r;
        cancel_ = false;
    }
    cv_.notify_all();
    if (hooks_.audit)
        hooks_.audit("/api/v1/firmware/rollouts/" + std::to_string(r["id"].get<std::int64_t>()),
                     "roll-out of " + img->id + " to " + std::to_string(units.size()) + " dispensers started");
    return r;
}

json FirmwareRollouts::get(std::int64_t id) const {
    {
        std::lock_guard<std::mutex> g(mu_);
        if (active_ && active_->value("id", 0) == id) return *active_;
    }
    if (auto s = store_.get_rollout(id)) return json::parse(*s);
    throw ApiError::not_found("no firmware roll-out " + std::to_string(id));
}

json FirmwareRollouts::list() const {
    json items = json::array();
    std::lock_guard<std::mutex> g(mu_);
    for (const std::string& s : store_.list_rollouts(false)) {
        json r = json::parse(s);
        if (active_ && active_->value("id", 0) == r.value("id", 0)) r = *active_;
        items.push_back(r);
    }
    return {{"items", items}};
}

json FirmwareRollouts::cancel(std::int64_t id, const std::string& by) {
    json r = get(id);
    {
        std::lock_guard<std::mutex> g(mu_);
        if (!active_ || active_->value("id", 0) != id)
            throw ApiError::conflict("roll-out " + std::to_string(id) + " is " + r.value("state", "") +
                                     ": only a running one can be cancelled");
        cancel_ = true;
        if (updating_.empty()) {
            // no unit in the middle: it ends now
            (*active_)["state"] = "cancelled";
            (*active_)["reason"] = "cancelled by " + by;
            (*active_)["finished_at"] = time::format_utc_ms(clock_.now_ms());
            r = *active_;
            save(r, false);
            active_.reset();
        } else {
            (*active_)["reason"] = "cancel asked by " + by + ": stopping after block of " + updating_;
            r = *active_;
        }
    }
    cv_.notify_all();
    if (hooks_.audit) hooks_.audit("/api/v1/firmware/rollouts/" + std::to_string(id), "roll-out cancel by " + by);
    return r;
}

bool FirmwareRollouts::updating(const std::string& dispenser) const {
    std::lock_guard<std::mutex> g(mu_);
    return !updating_.empty() && updating_ == dispenser;
}

void FirmwareRollouts::save(const json& r, bool active) {
    try {
        store_.put_rollout(r.at("id").get<std::int64_t>(), r.dump(), active, clock_.now_ms());
    } catch (const std::exception& e) {
        spdlog::error("firmware roll-out {} not saved: {}", r.value("id", 0), e.what());
    }
}

void FirmwareRollouts::run() {
    std::unique_lock<std::mutex> lk(mu_);
    while (!stop_) {
        lk.unlock();
        bool worked = false;
        try {
            worked = step();
        } catch (const std::exception& e) {
            spdlog::error("firmware roll-out: {}", e.what());
        }
        lk.lock();
        if (!worked) cv_.wait_for(lk, std::chrono::milliseconds(500));
    }
}

bool FirmwareRollouts::step() {
    json r;
    {
        std::lock_guard<std::mutex> g(mu_);
        if (!active_ || stop_) return false;
        r = *active_;
    }
    const std::int64_t id = r["id"].get<std::int64_t>();
    const std::string path = "/api/v1/firmware/rollouts/" + std::to_string(id);
    const auto finish = [&](const std::string& state, const std::string& reason) {
        r["state"] = state;
        r["reason"] = reason;
        r["finished_at"] = time::format_utc_ms(clock_.now_ms());
        {
            std::lock_guard<std::mutex> g(mu_);
            save(r, false);
            active_.reset();
            updating_.clear();
        }
        if (hooks_.audit) hooks_.audit(path, "roll-out " + state + ": " + reason);
        if (hooks_.event)
            hooks_.event("firmware roll-out " + std::to_string(id) + " " + state + ": " + reason, state != "done");
        return true;
    };
    const auto image = load_image(r["image"].get<std::string>());
    if (!image) return finish("failed", "the image " + r["image"].get<std::string>() + " is no longer in the store");

    // the next unit: one at a time (so never two of a line or a zone at once), not while its pond eats
    const std::int64_t now = clock_.now_ms();
    const double s_per_block = s_per_block_ > 0 ? s_per_block_ : opt_.first_block_s;
    const double real_s = opt_.overhead_s + s_per_block * image->blocks();
    const auto window_ms = static_cast<std::int64_t>(1.5 * real_s * 1000.0 * clock_.scale());
    json* next = nullptr;
    bool left = false;
    for (json& u : r["units"]) {
        const std::string s = u["state"].get<std::string>();
        if (s == "done") continue;
        left = true;
        if (s == "updating") {  // a restart in the middle: the unit kept its progress, go on
            next = &u;
            break;
        }
        if (u.contains("retry_at_ms") && u["retry_at_ms"].get<std::int64_t>() > steady_ms()) continue;
        if (auto why = hooks_.meal_conflict(u["pond"].get<std::string>(), window_ms)) {
            if (u["reason"] != *why) {
                u["state"] = "waiting";
                u["reason"] = *why;
                std::lock_guard<std::mutex> g(mu_);
                if (active_) *active_ = r;
                save(r, true);
            }
            continue;  // looked at again at the next step: the units go in their listed order
        }
        next = &u;
        break;
    }
    {
        std::lock_guard<std::mutex> g(mu_);
        if (cancel_) {
            cancel_ = false;
            return finish("cancelled", "cancelled");
        }
        if (active_) *active_ = r;  // the retry marks
    }
    if (!left) {
        std::string summary;
        for (const json& u : r["units"]) summary += (summary.empty() ? "" : ", ") + u["dispenser"].get<std::string>();
        return finish("done", "every unit reports " + image->version() + " (" + summary + ")");
    }
    if (next == nullptr) return false;
    bus::RegisterPort* port = hooks_.port ? hooks_.port() : nullptr;
    if (port == nullptr) return false;

    json& u = *next;
    const std::string dispenser = u["dispenser"].get<std::string>();
    u["state"] = "updating";
    u["reason"] = "";
    u["attempts"] = u["attempts"].get<int>() + 1;
    if (u["started_at"].is_null()) u["started_at"] = time::format_utc_ms(now);
    {
        std::lock_guard<std::mutex> g(mu_);
        updating_ = dispenser;
        *active_ = r;
        save(r, true);
    }
    auto last_save = Clock::now();
    PushOptions po = opt_.push;
    // a later attempt of this roll-out (a link lost, a gateway restart) goes on where the unit stands; the first
    // starts a fresh transfer, whatever the unit holds (see PushOptions::may_resume)
    po.may_resume = u.value("transfer_begun", false);
    const PushResult res = push_image(
        *port, u["bus"].get<std::string>(), u["unit_id"].get<int>(), *image, po,
        [&](const PushProgress& pr) {
            // kept before the first block goes: a gateway killed from here on resumes this transfer
            const bool begun_now = pr.step == "transfer" && !u.value("transfer_begun", false);
            if (begun_now) u["transfer_begun"] = true;
            u["step"] = pr.step;
            u["next_block"] = pr.next_block;
            u["total_blocks"] = pr.total_blocks;
            if (pr.resumed_from) u["resumed_from"] = *pr.resumed_from;  // this attempt's start
            std::lock_guard<std::mutex> g(mu_);
            if (active_) *active_ = r;
            if (begun_now || Clock::now() - last_save > std::chrono::seconds(1) || pr.step != "transfer") {
                save(r, true);
                last_save = Clock::now();
            }
        },
        [&] {
            std::lock_guard<std::mutex> g(mu_);
            return cancel_ || stop_;
        });
    u["retries"] = u.value("retries", 0) + static_cast<int>(res.retries);
    bool stopping = false;
    {
        std::lock_guard<std::mutex> g(mu_);
        stopping = stop_;
    }
    switch (res.outcome) {
        case PushResult::Outcome::kUpdated:
            if (res.blocks_sent > 0) s_per_block_ = res.transfer_s / res.blocks_sent;
            u["state"] = "done";
            u["version_after"] = res.version_after;
            u["transfer_s"] = res.transfer_s;
            u["finished_at"] = time::format_utc_ms(clock_.now_ms());
            u.erase("retry_at_ms");
            if (hooks_.audit)
                hooks_.audit(path, dispenser + " updated to " + res.version_after + " (resumed from block " +
                                       std::to_string(res.resumed_from) + ", " + std::to_string(res.blocks_sent) +
                                       " blocks in " + std::to_string(res.transfer_s) + " s)");
            break;
        case PushResult::Outcome::kRefusedBusy:
            u["state"] = "waiting";
            u["reason"] = res.error + "; tried again later";
            u["retry_at_ms"] = steady_ms() + opt_.retry_refused.count();
            if (hooks_.audit) hooks_.audit(path, dispenser + " refused: " + res.error);
            break;
        case PushResult::Outcome::kCancelled:
            if (stopping) {  // the gateway stops: the unit stays "updating", the next run resumes it
                std::lock_guard<std::mutex> g(mu_);
                save(r, true);
                updating_.clear();
                return false;
            }
            u["state"] = "cancelled";
            u["reason"] = res.error;
            return finish("cancelled", dispenser + ": " + res.error);
        case PushResult::Outcome::kFailed:
            u["state"] = "failed";
            u["reason"] = res.error;
            u["finished_at"] = time::format_utc_ms(clock_.now_ms());
            if (hooks_.audit) hooks_.audit(path, dispenser + " failed: " + res.error);
            return finish("failed", "stopped at the first failure: " + dispenser + ": " + res.error);
    }
    {
        std::lock_guard<std::mutex> g(mu_);
        updating_.clear();
        if (active_) *active_ = r;
        save(r, true);
    }
    return true;
}

}  // namespace feeder::service
