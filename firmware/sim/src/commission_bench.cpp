// The commissioning bench: the gateway's procedure drives a blank unit through Modbus frames in-process; the harness's unit beside it.
//
// The unit is the firmware on its host board (board::HostUnit, the same object feeder-sitl puts on
// a pseudo-terminal); the procedure reaches it only through RTU frames to its slave, and doses
// through the dose_command block, as the bridge does. Time is the plant's: a wait runs the
// control ticks, so fifteen simulated minutes take seconds. The only hands are the bench's:
// they put the calibration masses on the tray and fill the hopper when asked.
#include "feeder/sim/commission_bench.hpp"

#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "feeder/board/host_board.hpp"
#include "feeder/commission/register_link.hpp"
#include "feeder/modbus_rtu.hpp"
#include "feeder/proto/registers.hpp"
#include "feeder/sim/dose_bench.hpp"
#include "feeder/sim/plant.hpp"

namespace feeder::sim {

using nlohmann::json;
namespace p = feeder::proto;
using commission::LinkError;

namespace {

// One simulated unit on a private line: plant, firmware, and the master's side of the frames.
class BenchUnit final : public commission::Registers {
public:
    BenchUnit(const Scenario& s, uint64_t plant_seed, const AppConfig* factory, uint8_t address)
        : address_(address), hz_(s.control_rate_hz) {
        PlantOptions po;
        po.seed = plant_seed;
        plant_ = std::make_unique<Plant>(s, po);
        unit_ = factory != nullptr
                    ? std::make_unique<board::HostUnit>(0x5100u + address, *factory, address)
                    : std::make_unique<board::HostUnit>(0x5100u + address, board::HostUnit::Blank{address});
    }

    void tick() {
        const SensorSample s = plant_->tick(cmd_);
        now_us_ += static_cast<uint32_t>(1e6 / hz_);
        t_s_ += 1.0 / hz_;
        cmd_ = unit_->tick(s, now_us_);
    }
    void run_s(double s) {
        for (long k = 0, n = std::lround(s * hz_); k < n; ++k) tick();
    }
    double now_s() const { return t_s_; }
    Plant& plant() { return *plant_; }
    const board::HostUnit& unit() const { return *unit_; }
    uint64_t frames() const { return frames_; }

    void read(uint8_t fc, uint16_t addr, uint16_t n, uint16_t* out) override {
        std::vector<uint8_t> req{address_,
                                 fc,
                                 static_cast<uint8_t>(addr >> 8),
                                 static_cast<uint8_t>(addr),
                                 static_cast<uint8_t>(n >> 8),
                                 static_cast<uint8_t>(n)};
        const std::vector<uint8_t> rep = transact(req);
        if (rep.size() != 5u + 2u * n || rep[2] != 2 * n) throw LinkError("bench: short read reply");
        for (uint16_t i = 0; i < n; ++i) out[i] = static_cast<uint16_t>(rep[3 + 2 * i] << 8 | rep[4 + 2 * i]);
    }
    void write(uint16_t addr, uint16_t n, const uint16_t* w) override {
        std::vector<uint8_t> req{address_,
                                 0x10,
                                 static_cast<uint8_t>(addr >> 8),
                                 static_cast<uint8_t>(addr),
                                 static_cast<uint8_t>(n >> 8),
                                 static_cast<uint8_t>(n),
                                 static_cast<uint8_t>(2 * n)};
        for (uint16_t i = 0; i < n; ++i) {
            req.push_back(static_cast<uint8_t>(w[i] >> 8));
            req.push_back(static_cast<uint8_t>(w[i]));
        }
        transact(req);
    }

private:
    std::vector<uint8_t> transact(std::vector<uint8_t> req) {
        const uint16_t crc = modbus_crc16(req.data(), req.size());
        req.push_back(static_cast<uint8_t>(crc));
        req.push_back(static_cast<uint8_t>(crc >> 8));
        ++frames_;
        // 115200 baud between control ticks: the frame arrives whole, the slave answers within
        // its t3.5 (a few ms of line time the plant does not notice)
        const uint32_t char_us = 96;
        uint32_t t = now_us_ + 1000;
        unit_->receive(req.data(), req.size(), t, char_us);
        std::vector<uint8_t> rep;
        for (int i = 0; i < 50 && rep.empty(); ++i) {
            t += 1000;
            rep = unit_->poll(t);
        }
        if (rep.size() < 5) throw LinkError("bench: the unit did not answer");
        const uint16_t got = static_cast<uint16_t>(rep[rep.size() - 2] | rep[rep.size() - 1] << 8);
        if (modbus_crc16(rep.data(), rep.size() - 2) != got) throw LinkError("bench: bad CRC in the reply");
        if ((rep[1] & 0x80) != 0)
            throw LinkError("exception " + std::to_string(rep[2]) + " to function " + std::to_string(req[1]));
        return rep;
    }

    uint8_t address_;
    double hz_;
    std::unique_ptr<Plant> plant_;
    std::unique_ptr<board::HostUnit> unit_;
    ActuatorCommand cmd_{};
    uint32_t now_us_ = 0;
    double t_s_ = 0;
    uint64_t frames_ = 0;
};

// A dose as the bridge runs one: the command block written with its commit key, then the
// journal's entry for the id. The plant's truth is taken 2 s after the end (the paper's protocol).
struct BenchDose {
    commission::DoseOutcomeOnLink outcome;
    double true_g = 0;
};
BenchDose run_bench_dose(BenchUnit& u, uint32_t id, double target_g, ControllerKind k, double timeout_s,
                         const std::function<void()>& meanwhile) {
    BenchDose out;
    const Truth t0 = u.plant().truth();
    const auto mg = static_cast<uint32_t>(std::lround(target_g * 1000.0));
    const uint16_t w[7] = {p::high16(id),
                           p::low16(id),
                           p::high16(mg),
                           p::low16(mg),
                           static_cast<uint16_t>(k),
                           static_cast<uint16_t>(p::dose_flags::kAutoRelease),
                           p::dose_commit::kStart};
    try {
        u.write(p::kRegCmdDoseId, 7, w);
    } catch (const LinkError& e) {
        out.outcome.outcome = "rejected";
        out.outcome.reason = e.what();
        return out;
    }
    const uint32_t before = u.unit().app().dose().finished_doses();
    double waited = 0;
    while (u.unit().app().dose().finished_doses() == before && waited < timeout_s) {
        u.run_s(0.5);
        waited += 0.5;
        if (meanwhile) meanwhile();
    }
    // the release that follows, then the paper's 2 s
    for (int i = 0; i < 200 && u.unit().app().dose().busy(); ++i) {
        u.run_s(0.1);
        if (meanwhile && i % 5 == 4) meanwhile();
    }
    for (int i = 0; i < 4; ++i) {
        u.run_s(0.5);
        if (meanwhile) meanwhile();
    }
    const JournalEntry* e = nullptr;
    const Journal& j = u.unit().app().dose().journal();
    for (int i = 0; i < j.count; ++i)
        if (j.recent(i)->dose_id == id) e = j.recent(i);
    if (e == nullptr) {
        out.outcome.outcome = "lost";
        out.outcome.reason = "no journal entry";
        return out;
    }
    const auto st = static_cast<DoseStatus>(e->status);
    out.outcome.delivered = st == DoseStatus::kDelivered;
    out.outcome.outcome = st == DoseStatus::kDelivered ? "delivered"
                          : st == DoseStatus::kAborted ? "aborted"
                                                       : "failed";
    out.outcome.reported_g = e->delivered_mg * 1e-3;
    if (!out.outcome.delivered) out.outcome.reason = fault_name(static_cast<FaultCode>(e->fault));
    const Truth& t1 = u.plant().truth();
    out.true_g = (t1.tray_g - t0.tray_g) + (t1.pond_g - t0.pond_g);
    return out;
}

// The bench's person: masses on the tray when asked, the hopper filled when asked, every fit accepted.
class BenchHands final : public commission::Operator {
public:
    explicit BenchHands(BenchUnit& u) : u_(u) {}
    void place(double mass_g, const std::string&, const std::function<void()>& meanwhile) override {
        u_.run_s(2.0);  // a person takes a moment
        meanwhile();
        u_.plant().remove_calibration_mass();
        if (mass_g > 0) u_.plant().add_calibration_mass(mass_g);
    }
    void fill_hopper(const std::string&, const std::function<void()>& meanwhile) override {
        u_.run_s(2.0);
        meanwhile();
        u_.plant().set_hopper(u_.plant().scenario().feeder.hopper_capacity_g);
        ++refills;
    }
    commission::Verdict review(const std::string&, const json&) override { return commission::Verdict::kAccept; }
    void progress(const std::string&, double, const std::string&) override {}
    int refills = 0;

private:
    BenchUnit& u_;
};

json coefficients(const AppConfig& c) {
    json pc = json::array(), bp = json::array();
    for (float x : c.estimator.paper_c) pc.push_back(x);
    for (float x : c.estimator.best_p) bp.push_back(x);
    return {{"lin_offset_counts", c.estimator.lin_offset_counts},
            {"lin_counts_per_g", c.estimator.lin_counts_per_g},
            {"paper_c", pc},
            {"best_p", bp},
            {"noise_g", c.estimator.noise_g},
            {"kp_duty_per_g", c.dose.controllers[0].kp_duty_per_g},
            {"nominal_flow_g_s", c.dose.nominal_flow_g_s},
            {"g_per_count", c.dose.g_per_count},
            {"deadzone_duty", c.dose.deadzone_duty},
            {"flow_delay_ticks", c.estimator.flow_delay_ticks},
            {"after_s", c.dose.after_s},
            {"reference_offset_g", c.dose.reference_offset_g}};
}

json evaluate(BenchUnit& u, int doses, uint32_t first_id, double& mae) {
    json rows = json::array();
    double sum = 0;
    int n = 0;
    for (int i = 0; i < doses; ++i) {
        const double target = i % 2 == 0 ? 25.0 : 100.0;
        if (u.plant().truth().hopper_g < 2 * target)
            u.plant().set_hopper(u.plant().scenario().feeder.hopper_capacity_g);
        const BenchDose d =
            run_bench_dose(u, first_id + static_cast<uint32_t>(i), target, ControllerKind::kFuzzy, 1200.0, nullptr);
        rows.push_back({{"target_g", target},
                        {"outcome", d.outcome.outcome},
                        {"reported_g", d.outcome.reported_g},
                        {"true_g", d.true_g},
                        {"error_g", d.true_g - target}});
        if (d.outcome.delivered) {
            sum += std::fabs(d.true_g - target);
            ++n;
        }
        u.run_s(5.0);
    }
    mae = n == doses ? sum / n : NAN;
    return rows;
}

}  // namespace

json bench_commission(const Scenario& s, const CommissionBenchOptions& o) {
    const uint64_t plant_seed = o.seed * 1000 + 1;
    json out;
    out["scenario"] = s.name;
    out["seed"] = o.seed;

    // the harness: today's commissioning inside the simulator, flashed as the factory's
    CommissionOptions co;
    co.seed = o.seed;
    const AppConfig hcfg = commission_by_harness(s, Pipeline::kBest, co, nullptr);
    {
        BenchUnit hu(s, plant_seed, &hcfg, 1);
        hu.run_s(10);
        double mae = 0;
        out["harness"]["doses"] = evaluate(hu, o.doses, 1000, mae);
        out["harness"]["mae_g"] = mae;
        out["harness"]["coefficients"] = coefficients(hcfg);
    }

    // the wire: a blank unit, the gateway's procedure over its registers
    BenchUnit wu(s, plant_seed, nullptr, 1);
    wu.run_s(10);
    uint32_t next_id = 500000;
    commission::LinkHooks hooks;
    hooks.now_s = [&] { return wu.now_s(); };
    hooks.wait_s = [&](double dt) { wu.run_s(dt); };
    hooks.dose = [&](double target_g, ControllerKind k, double timeout_s, const std::function<void()>& meanwhile) {
        return run_bench_dose(wu, next_id++, target_g, k, timeout_s, meanwhile).outcome;
    };
    commission::RegisterLink link(wu, hooks);
    BenchHands hands(wu);
    commission::CommissionPlan plan;
    plan.seed = o.seed;
    plan.tray_capacity_g = static_cast<float>(s.feeder.tray_capacity_g);
    plan.hopper_capacity_g = s.feeder.hopper_capacity_g;
    commission::Commissioner c(link, hands, plan);
    const double t0 = wu.now_s();
    AppConfig wcfg;
    try {
        wcfg = c.run();
    } catch (const std::exception& e) {
        out["wire"]["error"] = e.what();
        out["wire"]["report"] = c.record().to_json();
        return out;
    }
    out["wire"]["seconds_simulated"] = wu.now_s() - t0;
    out["wire"]["requests"] = link.requests();
    out["wire"]["sample_batches"] = link.batches();
    out["wire"]["refills"] = hands.refills;
    out["wire"]["report"] = c.record().to_json();
    out["wire"]["coefficients"] = coefficients(wcfg);
    double mae = 0;
    out["wire"]["doses"] = evaluate(wu, o.doses, 2000, mae);
    out["wire"]["mae_g"] = mae;
    // The wire's doses above run on the commissioned plant some 900 s on, the harness's on a fresh
    // one at 10 s: other waves and flow noise, which moves a 10-dose MAE by some 0.05 g. Paired:
    // the wire's configuration on the harness's evaluation plant (same seed, same start), dose
    // for dose under the same sea, so the difference is the commissioning's alone.
    {
        BenchUnit pu(s, plant_seed, &wcfg, 1);
        pu.run_s(10);
        double pmae = 0;
        out["paired"]["doses"] = evaluate(pu, o.doses, 1000, pmae);
        out["paired"]["wire_mae_g"] = pmae;
        out["paired"]["harness_mae_g"] = out["harness"]["mae_g"];
        out["paired"]["difference_g"] = pmae - out["harness"]["mae_g"].get<double>();
    }
    out["coefficients"] = {{"wire", out["wire"]["coefficients"]}, {"harness", out["harness"]["coefficients"]}};
    return out;
}

}  // namespace feeder::sim
