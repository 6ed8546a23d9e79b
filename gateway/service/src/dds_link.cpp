// DdsLink: DoseCommandMsg / StopAll written to the bridges, their topics read back as bus::*Msg; the register tunnel beside them.
#include <atomic>
#include <cstring>
#include <map>
#include <mutex>
#include <stdexcept>
#include <utility>

#include <spdlog/spdlog.h>

#include "feeder/bus/dds_register_client.hpp"
#include "feeder/dds/dds.hpp"
#include "feeder/dds/strings.hpp"
#include "feeder/dds/topic_map.hpp"
#include "feeder/service/dose_link.hpp"

namespace feeder::service {

namespace {

using dds::from_dds;
using dds::put;

// The identify field that did not match is the bridge's finding, not on the wire: "ok" tells a
// compatible unit from one whose reason is unknown here.
bus::UnitIdentityMsg identity_from_dds(const feeder_UnitIdentity& s) {
    bus::UnitIdentityMsg m = from_dds(s);
    m.mismatch = s.compatible ? "ok" : "";
    return m;
}

class DdsLink final : public DoseLink {
public:
    DdsLink(int domain, bus::BridgeSink& sink, Post post)
        : pp_(static_cast<dds_domainid_t>(domain)),
          cmd_(pp_),
          stop_(pp_),
          beat_w_(pp_),
          hold_w_(pp_),
          claim_w_(pp_),
          planned_w_(pp_),
          state_r_(pp_),
          progress_r_(pp_),
          result_r_(pp_),
          identity_r_(pp_),
          health_r_(pp_),
          registers_(pp_),
          sink_(sink),
          post_(std::move(post)),
          // Each loop converts on its DDS thread and posts the plain struct to the core.
          // Unit states come at the poll rate of every unit (5 Hz each): only the newest per unit
          // matters, so they are coalesced and at most one drain is queued at a time. A slow core
          // then never builds a backlog of stale states in front of the scheduler's tick.
          state_loop_(state_r_,
                      [this](const dds::Sample<feeder_UnitState>& s) {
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
          progress_loop_(progress_r_,
                         [this](const dds::Sample<feeder_DoseProgress>& s) {
                             if (s.valid()) forward([m = from_dds(s.value), this] { sink_.on_dose_progress(m); });
                         }),
          result_loop_(result_r_,
                       [this](const dds::Sample<feeder_DoseResult>& s) {
                           if (s.valid()) forward([m = from_dds(s.value), this] { sink_.on_dose_result(m); });
                       }),
          identity_loop_(identity_r_,
                         [this](const dds::Sample<feeder_UnitIdentity>& s) {
                             if (s.valid())
                                 forward([m = identity_from_dds(s.value), this] { sink_.on_unit_identity(m); });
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
        const feeder_DoseCommandMsg c = dds::to_dds(r);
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

    void heartbeat(std::int64_t farm_ms, double scale) override {
        feeder_GatewayHeartbeat b{};
        b.beat = ++beat_;
        b.farm_time_ms = static_cast<uint64_t>(farm_ms);
        b.farm_scale = static_cast<float>(scale);
        b.stamp_ns = static_cast<uint64_t>(dds_time());
        beat_w_.write(b);
    }

    void feeding_hold(const std::string& pond, bool held, const std::string& reason) override {
        feeder_FeedingHold h{};
        put(h.pond, pond);
        h.held = held;
        put(h.reason, reason);
        h.stamp_ns = static_cast<uint64_t>(dds_time());
        hold_w_.write(h);
    }

    void meal_claim(const std::string& meal_key, const std::string& decision) override {
        feeder_MealClaim c{};
        put(c.meal_key, meal_key);
        put(c.decision, decision);
        c.stamp_ns = static_cast<uint64_t>(dds_time());
        claim_w_.write(c);
    }

    void planned_dose(const std::string& bus, const bus::PlannedDoseIn& d) override {
        feeder_PlannedDose p{};
        put(p.bus, bus);
        p.unit_id = static_cast<uint16_t>(d.unit);
        p.dose_id = d.dose_id;
        p.target_mg = d.target_mg;
        p.controller = d.controller;
        p.flags = d.flags;
        put(p.pond, d.pond);
        put(p.meal_key, d.meal_key);
        put(p.local_date, d.local_date);
        p.start_ms = static_cast<uint64_t>(d.start_ms);
        p.grace_ms = static_cast<uint32_t>(d.grace_ms);
        p.window_end_ms = static_cast<uint64_t>(d.window_end_ms);
        p.meal_doses = static_cast<uint16_t>(d.meal_doses);
        p.meal_cap = static_cast<float>(d.meal_cap);
        p.day_cap = static_cast<float>(d.day_cap);
        planned_w_.write(p);
    }

    void planned_dose_over(const std::string& bus, int unit, std::uint32_t dose_id) override {
        feeder_PlannedDose key{};  // only the key fields count for an unregister
        put(key.bus, bus);
        key.unit_id = static_cast<uint16_t>(unit);
        key.dose_id = dose_id;
        planned_w_.unregister(key);
    }

    int bridges_matched() const override { return static_cast<int>(cmd_.matched_readers()); }

    bus::RegisterPort* registers() override { return &registers_; }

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
    dds::Writer<feeder_GatewayHeartbeat> beat_w_;
    dds::Writer<feeder_FeedingHold> hold_w_;
    dds::Writer<feeder_MealClaim> claim_w_;
    dds::Writer<feeder_PlannedDose> planned_w_;
    std::atomic<uint32_t> beat_{0};
    dds::Reader<feeder_UnitState> state_r_;
    dds::Reader<feeder_DoseProgress> progress_r_;
    dds::Reader<feeder_DoseResult> result_r_;
    dds::Reader<feeder_UnitIdentity> identity_r_;
    dds::Reader<feeder_BusHealth> health_r_;
    bus::DdsRegisterClient registers_;  // its own reader thread: replies wake callers, never the core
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
