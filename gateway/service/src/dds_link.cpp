// DdsLink: DoseCommandMsg / StopAll written to the bridges, their topics read back as bus::*Msg.
#include <atomic>
#include <map>
#include <mutex>
#include <utility>
#include <cstring>
#include <stdexcept>

#include <spdlog/spdlog.h>

#include "feeder/dds/dds.hpp"
#include "feeder/dds/strings.hpp"
#include "feeder/service/dose_link.hpp"

namespace feeder::service {

namespace {

using dds::get;
using dds::put;

bus::UnitStateMsg from_dds(const feeder_UnitState& s) {
    bus::UnitStateMsg m;
    m.bus = get(s.bus);
    m.unit = s.unit_id;
    m.stamp_ns = s.stamp_ns;
    m.online = s.online;
    auto& l = m.live;
    l.mode = s.mode;
    l.dose_state = s.dose_state;
    l.fault_bits = s.fault_bits;
    l.last_fault = s.last_fault;
    l.mass_raw_mg = s.mass_raw_mg;
    l.mass_filtered_mg = s.mass_filtered_mg;
    l.mass_sigma_mg = s.mass_sigma_mg;
    l.flow_mg_s = s.flow_mg_s;
    l.hopper_mg = s.hopper_mg;
    l.duty = s.duty;
    l.pitch = s.pitch;
    l.roll = s.roll;
    l.dose_id = s.dose_id;
    l.doses_finished = s.doses_finished;
    l.uptime_s = s.uptime_s;
    l.time_s = s.time_s;
    return m;
}

bus::DoseProgressMsg from_dds(const feeder_DoseProgress& s) {
    bus::DoseProgressMsg m;
    m.bus = get(s.bus);
    m.unit = s.unit_id;
    m.dose_id = s.dose_id;
    m.stamp_ns = s.stamp_ns;
    m.dose_state = s.dose_state;
    m.status = s.status;
    m.target_mg = s.target_mg;
    m.delivered_mg = s.delivered_mg;
    m.progress = s.progress;
    m.elapsed_ds = s.elapsed_ds;
    return m;
}

bus::DoseResultMsg from_dds(const feeder_DoseResult& s) {
    bus::DoseResultMsg m;
    m.bus = get(s.bus);
    m.unit = s.unit_id;
    m.dose_id = s.dose_id;
    m.journal_sequence = s.journal_sequence;
    m.target_mg = s.target_mg;
    m.delivered_mg = s.delivered_mg;
    m.status = s.status;
    m.fault = s.fault;
    m.controller = s.controller;
    m.cycles = s.cycles;
    m.start_s = s.start_s;
    m.duration_ds = s.duration_ds;
    return m;
}

bus::UnitIdentityMsg from_dds(const feeder_UnitIdentity& s) {
    bus::UnitIdentityMsg m;
    m.bus = get(s.bus);
    m.unit = s.unit_id;
    m.id.vendor = s.vendor;
    m.id.model = s.model;
    m.id.hw_revision = s.hw_revision;
    m.id.fw_major = s.fw_major;
    m.id.fw_minor = s.fw_minor;
    m.id.fw_patch = s.fw_patch;
    m.id.protocol_version = s.protocol_version;
    m.id.schema_hash = s.schema_hash;
    m.id.serial = s.serial;
    m.compatible = s.compatible;
    m.mismatch = s.compatible ? "ok" : "";
    return m;
}

bus::BusHealthMsg from_dds(const feeder_BusHealth& s) {
    bus::BusHealthMsg m;
    m.bus = get(s.bus);
    m.stamp_ns = s.stamp_ns;
    m.units_configured = s.units_configured;
    m.units_online = s.units_online;
    m.units_incompatible = s.units_incompatible;
    m.requests = s.requests;
    m.timeouts = s.timeouts;
    m.crc_errors = s.crc_errors;
    m.exceptions = s.exceptions;
    m.poll_period_ms = s.poll_period_ms;
    return m;
}

class DdsLink final : public DoseLink {
public:
    DdsLink(int domain, bus::BridgeSink& sink, Post post)
        : pp_(static_cast<dds_domainid_t>(domain)),
          cmd_(pp_),
          stop_(pp_),
          state_r_(pp_),
          progress_r_(pp_),
          result_r_(pp_),
          identity_r_(pp_),
          health_r_(pp_),
          sink_(sink),
          post_(std::move(post)),
          // Each loop converts on its DDS thread and posts the plain struct to the core.
          // Unit states come at the poll rate of every unit (5 Hz each): only the newest per unit
          // matters, so they are coalesced and at most one drain is queued at a time. A slow core
          // then never builds a backlog of stale states in front of the scheduler's tick.
          state_loop_(state_r_, [this](const dds::Sample<feeder_UnitState>& s) {
              if (!s.valid()) return;
              bus::UnitStateMsg m = from_dds(s.value);
              bool schedule = false;
              {
                  std::lock_guard<std::mutex> g(pending_mu_);
                  pending_states_[{m.bus, m.unit}] = std::move(m);
                  schedule = !drain_queued_;
                  drain_queued_ = true;
              }
              if (schedule) forward([this] { drain_states(); });
          }),
          progress_loop_(progress_r_, [this](const dds::Sample<feeder_DoseProgress>& s) {
              if (s.valid()) forward([m = from_dds(s.value), this] { sink_.on_dose_progress(m); });
          }),
          result_loop_(result_r_, [this](const dds::Sample<feeder_DoseResult>& s) {
              if (s.valid()) forward([m = from_dds(s.value), this] { sink_.on_dose_result(m); });
          }),
          identity_loop_(identity_r_, [this](const dds::Sample<feeder_UnitIdentity>& s) {
              if (s.valid()) forward([m = from_dds(s.value), this] { sink_.on_unit_identity(m); });
          }),
          health_loop_(health_r_, [this](const dds::Sample<feeder_BusHealth>& s) {
              if (s.valid()) forward([m = from_dds(s.value), this] { sink_.on_bus_health(m); });
          }) {}

    ~DdsLink() override {
        // no callback may run into a half-destroyed link
        state_loop_.stop();
        progress_loop_.stop();
        result_loop_.stop();
        identity_loop_.stop();
        health_loop_.stop();
    }

    void send(const bus::DoseRequest& r) override {
        feeder_DoseCommandMsg c{};
        put(c.bus, r.bus);
        c.unit_id = static_cast<uint16_t>(r.unit);
        c.dose_id = r.dose_id;
        c.target_mg = r.target_mg;
        c.controller = r.controller;
        c.flags = r.flags;
        try {
            cmd_.write(c);
        } catch (const std::exception& e) {
            throw std::runtime_error(std::string("DDS write of dose command failed: ") + e.what());
        }
    }

    void stop_all(const std::string& bus, const std::string& reason) override {
        feeder_StopAll s{};
        put(s.bus, bus);
        s.stop_sequence = ++stop_seq_;
        put(s.reason, reason);
        stop_.write(s);
    }

    int bridges_matched() const override { return static_cast<int>(cmd_.matched_readers()); }

private:
    void drain_states() {
        std::map<std::pair<std::string, int>, bus::UnitStateMsg> batch;
        {
            std::lock_guard<std::mutex> g(pending_mu_);
            batch.swap(pending_states_);
            drain_queued_ = false;
        }
        for (const auto& [key, m] : batch) sink_.on_unit_state(m);
    }

    template <class F>
    void forward(F&& f) {
        post_(std::function<void()>(std::forward<F>(f)));
    }

    dds::Participant pp_;
    dds::Writer<feeder_DoseCommandMsg> cmd_;
    dds::Writer<feeder_StopAll> stop_;
    dds::Reader<feeder_UnitState> state_r_;
    dds::Reader<feeder_DoseProgress> progress_r_;
    dds::Reader<feeder_DoseResult> result_r_;
    dds::Reader<feeder_UnitIdentity> identity_r_;
    dds::Reader<feeder_BusHealth> health_r_;
    bus::BridgeSink& sink_;
    Post post_;
    std::atomic<uint32_t> stop_seq_{0};
    std::mutex pending_mu_;
    std::map<std::pair<std::string, int>, bus::UnitStateMsg> pending_states_;
    bool drain_queued_ = false;
    dds::TakeLoop<feeder_UnitState> state_loop_;
    dds::TakeLoop<feeder_DoseProgress> progress_loop_;
    dds::TakeLoop<feeder_DoseResult> result_loop_;
    dds::TakeLoop<feeder_UnitIdentity> identity_loop_;
    dds::TakeLoop<feeder_BusHealth> health_loop_;
};

}  // namespace

std::unique_ptr<DoseLink> make_dds_link(int domain, bus::BridgeSink& sink, Post post) {
    return std::make_unique<DdsLink>(domain, sink, std::move(post));
}

}  // namespace feeder::service
