// Shared by the service's tests: a farm in a temporary folder, a recording DoseLink, unit reports, openapi.json.
#pragma once

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <stdlib.h>

#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "feeder/api/api.hpp"
#include "feeder/bus/bridge.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/service/core.hpp"
#include "feeder/service/dose_link.hpp"
#include "feeder/service/meal_calendar.hpp"

namespace feeder::service::testing {

namespace fs = std::filesystem;
using nlohmann::json;

// The bridges as the core sees them: every command is recorded.
class FakeLink : public DoseLink {
public:
    void send(const bus::DoseRequest& r) override {
        std::lock_guard<std::mutex> g(mu);
        if (fail) throw std::runtime_error("link down");
        sent.push_back(r);
    }
    void stop_all(const std::string& bus, const std::string&) override { stops.push_back(bus); }
    int bridges_matched() const override { return 2; }
    // issue 20: the doses handed to the lines ahead, and those unregistered once their meal is over
    void planned_dose(const std::string&, const bus::PlannedDoseIn& d) override {
        std::lock_guard<std::mutex> g(mu);
        planned.push_back(d.dose_id);
    }
    void planned_dose_over(const std::string&, int, std::uint32_t dose_id) override {
        std::lock_guard<std::mutex> g(mu);
        planned_over.push_back(dose_id);
    }
    std::mutex mu;
    std::vector<bus::DoseRequest> sent;
    std::vector<std::uint32_t> planned, planned_over;
    std::vector<std::string> stops;
    bool fail = false;
};

// config/farm-example.json (pond-a, pond-b; line-a and line-b, units 1..3 each; UTC+7) with a
// stock sampled on 2026-12-10, in a folder removed at the end.
class FarmDir {
public:
    FarmDir() {
        std::string tmpl = (fs::temp_directory_path() / "feeder-service-XXXXXX").string();
        if (!mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp");
        dir = tmpl;
        json farm = json::parse(std::ifstream(std::string(FEEDER_CONFIG_DIR) + "/farm-example.json"));
        for (auto& p : farm["ponds"]) {
            p["stock"]["count"] = 600;
            p["stock"]["sampled_on"] = "2026-12-10";
        }
        std::ofstream(dir / "farm.json") << farm.dump();
    }
    ~FarmDir() { fs::remove_all(dir); }
    FarmDir(const FarmDir&) = delete;
    FarmDir& operator=(const FarmDir&) = delete;

    fs::path config() const { return dir / "farm.json"; }
    fs::path db() const { return dir / "gateway.db"; }
    fs::path dir;
};

// A core on the farm folder's config and data, on `clock`, sending its doses to `link`.
inline std::unique_ptr<GatewayCore> core_on(const FarmDir& farm, const FarmClock& clock, DoseLink& link) {
    CoreOptions o;
    o.config_path = farm.config();
    o.data_dir = farm.dir / "data";
    o.clock = clock;
    auto core = std::make_unique<GatewayCore>(o);
    core->set_link(&link);
    return core;
}

// gateway/api/openapi.json, as the API embeds it.
inline const json& openapi() {
    static const json d = json::parse(api::Api::openapi_text());
    return d;
}

// Farm time "YYYY-MM-DDTHH:MM" local (UTC+7) as ms.
inline TimeMs local(const std::string& s) { return parse_utc(s + ":00+07:00"); }

// A ready unit with a full hopper (900 g), as the bridge reports it.
inline bus::UnitStateMsg ready_unit(const std::string& bus, int unit, std::uint32_t fault_bits = 0) {
    bus::UnitStateMsg m;
    m.bus = bus;
    m.unit = unit;
    m.online = true;
    m.live.mode = proto::unit_mode::kReady;
    m.live.hopper_mg = 900'000;
    m.live.fault_bits = static_cast<std::uint16_t>(fault_bits);
    return m;
}

// The unit's result for a command: delivered 40 mg over, or half of it with a motor stall.
inline bus::DoseResultMsg result_of(const bus::DoseRequest& r, std::uint16_t status = proto::dose_status::kDelivered) {
    bus::DoseResultMsg m;
    m.bus = r.bus;
    m.unit = r.unit;
    m.dose_id = r.dose_id;
    m.journal_sequence = 1;
    m.target_mg = r.target_mg;
    m.delivered_mg = status == proto::dose_status::kDelivered ? r.target_mg + 40 : r.target_mg / 2;
    m.status = status;
    m.fault = status == proto::dose_status::kDelivered ? 0 : proto::fault_code::kMotorStall;
    return m;
}

// Half-way through a command, in the fill state.
inline bus::DoseProgressMsg progress_of(const bus::DoseRequest& r) {
    bus::DoseProgressMsg m;
    m.bus = r.bus;
    m.unit = r.unit;
    m.dose_id = r.dose_id;
    m.delivered_mg = r.target_mg / 2;
    m.progress = 50;
    m.dose_state = proto::dose_state::kFill;
    m.status = proto::dose_status::kRunning;
    m.elapsed_ds = 42;
    return m;
}

// A dose the bridge ended itself, without a unit's journal entry (refused, cancelled by a stop-all, unknown to
// the unit): failed, nothing delivered, with the bridge's outcome, reason and fault.
inline bus::DoseResultMsg bridge_end_of(const bus::DoseRequest& r, std::uint8_t outcome, const std::string& reason,
                                        std::uint16_t fault = 0) {
    bus::DoseResultMsg m;
    m.bus = r.bus;
    m.unit = r.unit;
    m.dose_id = r.dose_id;
    m.target_mg = r.target_mg;
    m.status = proto::dose_status::kFailed;
    m.fault = fault;
    m.outcome = outcome;
    m.reason = reason;
    return m;
}

// The bridge's "I hold it" for a command: a progress of status none, nothing measured yet.
inline bus::DoseProgressMsg held_of(const bus::DoseRequest& r) {
    bus::DoseProgressMsg m;
    m.bus = r.bus;
    m.unit = r.unit;
    m.dose_id = r.dose_id;
    m.target_mg = r.target_mg;
    m.dose_state = proto::dose_state::kIdle;
    m.status = proto::dose_status::kNone;
    return m;
}

// Another connection holding the database's write lock: the store's writer waits (its busy timeout is 5 s) as it
// would behind a slow disk, so whatever waits for a commit waits too.
class WriteLockHolder {
public:
    explicit WriteLockHolder(const std::string& path) {
        if (sqlite3_open(path.c_str(), &db_) != SQLITE_OK) throw std::runtime_error("open " + path);
        if (sqlite3_exec(db_, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr) != SQLITE_OK)
            throw std::runtime_error(std::string("BEGIN IMMEDIATE: ") + sqlite3_errmsg(db_));
    }
    void release() {
        if (db_ == nullptr) return;
        sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
        sqlite3_close(db_);
        db_ = nullptr;
    }
    ~WriteLockHolder() { release(); }
    WriteLockHolder(const WriteLockHolder&) = delete;
    WriteLockHolder& operator=(const WriteLockHolder&) = delete;

private:
    sqlite3* db_ = nullptr;
};

}  // namespace feeder::service::testing
