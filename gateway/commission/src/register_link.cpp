// RegisterLink: the commissioning blocks of the register map (recorder, step test, configuration) read and written.
#include "feeder/commission/register_link.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include "feeder/proto/config_image.hpp"
#include "feeder/proto/registers.hpp"

namespace feeder::commission {

namespace p = feeder::proto;

namespace {

constexpr uint8_t kReadHolding = 0x03, kReadInput = 0x04;

const p::BlockInfo& block(uint8_t b) { return p::kBlocks[b]; }

uint32_t u32_at(const uint16_t* w, uint16_t block_first, uint16_t reg) {
    return p::join32(w[reg - block_first], w[reg - block_first + 1]);
}
float f32_at(const uint16_t* w, uint16_t block_first, uint16_t reg) {
    return p::f32_from_bits(u32_at(w, block_first, reg));
}

std::string name_or(const char* n, uint32_t v) { return n != nullptr ? n : std::to_string(v); }

uint16_t ds(double s) { return static_cast<uint16_t>(std::clamp<long>(std::lround(s * 10.0), 1, 6000)); }
uint16_t pct(double duty) { return static_cast<uint16_t>(std::clamp<long>(std::lround(duty * 10000.0), 0, 10000)); }

}  // namespace

void RegisterLink::command(uint16_t key) {
    const uint16_t w[1] = {key};
    write(p::kRegUnitCommand, 1, w);
}

LiveView RegisterLink::live() {
    const p::BlockInfo& b = block(p::kBlockLiveState);
    std::vector<uint16_t> w(b.words);
    LiveView v;
    try {
        read(kReadInput, b.first, b.words, w.data());
    } catch (const LinkError&) {
        return v;  // offline
    }
    v.online = true;
    const uint16_t mode = w[p::kRegMode - b.first];
    v.mode = name_or(p::unit_mode::name(mode), mode);
    v.configured = mode != p::unit_mode::kNotConfigured;
    v.busy = mode == p::unit_mode::kDosing || mode == p::unit_mode::kRecording ||
             w[p::kRegDoseState - b.first] != p::dose_state::kIdle;
    const auto hopper_mg = static_cast<int32_t>(u32_at(w.data(), b.first, p::kRegHopperMg));
    v.hopper_g = hopper_mg < 0 ? -1.0 : hopper_mg * 1e-3;
    return v;
}

void RegisterLink::start_recording() {
    const uint16_t w[1] = {p::sample_command::kStart};
    write(p::kRegSmpCommand, 1, w);
    rewind();
}

void RegisterLink::rewind() {
    // a new recording numbers its samples from 0: the unit's cursor may still point past the last one
    next_sample_ = 0;
    const uint16_t sel[2] = {0, 0};
    write(p::kRegSmpSelect, 2, sel);
}

void RegisterLink::stop_recording() {
    const uint16_t w[1] = {p::sample_command::kStop};
    write(p::kRegSmpCommand, 1, w);
}

void RegisterLink::pull_samples(std::vector<RecordedSample>& out) {
    const p::BlockInfo& b = block(p::kBlockSampleBatch);
    std::vector<uint16_t> w(b.words);
    // batches until the unit has nothing newer: one read each (the read moves the unit's cursor)
    for (int guard = 0; guard < 64; ++guard) {
        read(kReadHolding, b.first, b.words, w.data());
        ++batches_;
        const uint32_t first = u32_at(w.data(), b.first, p::kRegSmpBFirst);
        const uint16_t n = w[p::kRegSmpBCount - b.first];
        if (n == 0) return;
        if (first > next_sample_) {
            // a reply was lost after the unit moved its cursor: ask again from what we have,
            // if the unit still holds it (otherwise the gap stays and the procedure sees it)
            uint16_t sel[2] = {p::high16(next_sample_), p::low16(next_sample_)};
            write(p::kRegSmpSelect, 2, sel);
            read(kReadHolding, b.first, b.words, w.data());
            ++batches_;
        }
        const uint32_t f2 = u32_at(w.data(), b.first, p::kRegSmpBFirst);
        const uint16_t n2 = w[p::kRegSmpBCount - b.first];
        for (uint16_t i = 0; i < n2; ++i) {
            const auto i16 = [&](uint16_t reg) { return static_cast<int16_t>(w[reg - b.first + i]); };
            RecordedSample s;
            s.number = f2 + i;
            if (s.number < next_sample_) continue;  // already have it
            s.sensors.load_counts = static_cast<int32_t>(
                p::join32(w[p::kRegSmpBLoadCounts - b.first + 2 * i], w[p::kRegSmpBLoadCounts - b.first + 2 * i + 1]));
            s.sensors.pitch_rad = i16(p::kRegSmpBPitch) * 1e-4f;
            s.sensors.roll_rad = i16(p::kRegSmpBRoll) * 1e-4f;
            s.sensors.gyro_rad_s[0] = i16(p::kRegSmpBGyroX) * 1e-3f;
            s.sensors.gyro_rad_s[1] = i16(p::kRegSmpBGyroY) * 1e-3f;
            s.sensors.gyro_rad_s[2] = i16(p::kRegSmpBGyroZ) * 1e-3f;
            s.sensors.accel_m_s2[0] = i16(p::kRegSmpBAccelX) * 1e-3f;
            s.sensors.accel_m_s2[1] = i16(p::kRegSmpBAccelY) * 1e-3f;
            s.sensors.accel_m_s2[2] = i16(p::kRegSmpBAccelZ) * 1e-3f;
            s.sensors.encoder_counts = w[p::kRegSmpBEncoder - b.first + i];
            const uint16_t fresh = w[p::kRegSmpBFresh - b.first + i];
            s.sensors.load_new = (fresh & 1u) != 0;
            s.sensors.imu_new = (fresh & 2u) != 0;
            s.duty = w[p::kRegSmpBDuty - b.first + i] * 1e-4f;
            const auto err = static_cast<int32_t>(
                p::join32(w[p::kRegSmpBErrorMg - b.first + 2 * i], w[p::kRegSmpBErrorMg - b.first + 2 * i + 1]));
            s.filling = err != INT32_MIN;
            s.error_g = s.filling ? static_cast<float>(err) * 1e-3f : 0.0f;
            out.push_back(s);
            next_sample_ = s.number + 1;
        }
        if (n2 < 8) return;  // drained
    }
}

void RegisterLink::start_identification(const IdentProfile& pr) {
    const p::BlockInfo& b = block(p::kBlockIdentProfile);
    std::vector<uint16_t> w(b.words, 0);
    read(kReadHolding, b.first, b.words, w.data());  // keep whatever this version adds
    w[p::kRegIdpBaselineDs - b.first] = ds(pr.baseline_s);
    w[p::kRegIdpStepDuty - b.first] = pct(pr.step_duty);
    w[p::kRegIdpStepDs - b.first] = ds(pr.step_s);
    w[p::kRegIdpRestDs - b.first] = ds(pr.rest_s);
    w[p::kRegIdpPulses - b.first] = static_cast<uint16_t>(std::clamp(pr.pulses, 0, 50));
    w[p::kRegIdpPulseOnDs - b.first] = ds(pr.pulse_on_s);
    w[p::kRegIdpPulseOffDs - b.first] = ds(pr.pulse_off_s);
    w[p::kRegIdpRampStepDuty - b.first] = pct(pr.ramp_step_duty);
    w[p::kRegIdpRampHoldDs - b.first] = ds(pr.ramp_hold_s);
    w[p::kRegIdpRampMaxDuty - b.first] = pct(pr.ramp_max_duty);
    w[p::kRegIdpMaxS - b.first] = static_cast<uint16_t>(std::clamp<long>(std::lround(pr.max_s), 1, 3600));
    const auto mg = static_cast<uint32_t>(std::clamp<long>(std::lround(pr.max_mass_g * 1000.0), 1000, 5000000));
    w[p::kRegIdpMaxMassMg - b.first] = p::high16(mg);
    w[p::kRegIdpMaxMassMg - b.first + 1] = p::low16(mg);
    write(b.first, b.words, w.data());
    try {
        command(p::unit_command::kIdentifyProfile);
    } catch (const LinkError& e) {
        const p::BlockInfo& st = block(p::kBlockIdentStatus);
        std::vector<uint16_t> r(st.words);
        read(kReadHolding, st.first, st.words, r.data());
        const uint16_t res = r[p::kRegIdsResult - st.first];
        throw LinkError(std::string("the unit refused its step test: ") + name_or(p::start_result::name(res), res) +
                        " (" + e.what() + ")");
    }
    rewind();
}

std::string RegisterLink::identification_state() {
    const p::BlockInfo& st = block(p::kBlockIdentStatus);
    std::vector<uint16_t> r(st.words);
    read(kReadHolding, st.first, st.words, r.data());
    const uint16_t s = r[p::kRegIdsState - st.first];
    if (s == p::ident_state::kRunning) return "running";
    if (s == p::ident_state::kDone) return "done";
    const uint16_t why = r[p::kRegIdsReason - st.first];
    return "aborted: " + name_or(p::fault_code::name(why), why);
}

void RegisterLink::stop_unit() { command(p::unit_command::kStop); }

void RegisterLink::hopper_refilled() { command(p::unit_command::kHopperRefilled); }

void RegisterLink::release_tray() {
    command(p::unit_command::kRelease);
    // the tray tips and comes back; the procedure goes on once the unit is idle again
    for (int i = 0; i < 200; ++i) {
        hooks_.wait_s(0.2);
        const LiveView v = live();
        if (v.online && !v.busy) return;
    }
    throw LinkError("the tray did not come back from its release within 40 s");
}

std::vector<uint16_t> RegisterLink::read_configuration(uint32_t& generation) {
    const p::BlockInfo& cs = block(p::kBlockConfigStatus);
    std::vector<uint16_t> st(cs.words);
    read(kReadHolding, cs.first, cs.words, st.data());
    if (st[p::kRegCfgState - cs.first] != p::config_state::kActive) {
        // someone staged values and never committed them, or a commit was refused (a rollback
        // the unit would not take): the blocks read back the staged image, so put the active
        // one back first
        const uint16_t c[2] = {0, p::config_command::kDiscard};
        write(p::kRegCfgCrc, 2, c);
        read(kReadHolding, cs.first, cs.words, st.data());
    }
    generation = u32_at(st.data(), cs.first, p::kRegCfgGeneration);
    std::vector<uint16_t> img;
    img.reserve(p::kConfigImageWords);
    for (uint8_t bi : p::kConfigImageBlocks) {
        const p::BlockInfo& b = block(bi);
        std::vector<uint16_t> w(b.words);
        for (uint16_t off = 0; off < b.words; off += 120) {
            const auto n = static_cast<uint16_t>(std::min<int>(120, b.words - off));
            read(kReadHolding, static_cast<uint16_t>(b.first + off), n, w.data() + off);
        }
        img.insert(img.end(), w.begin(), w.end());
    }
    if (p::crc16_modbus(img.data(), static_cast<uint16_t>(img.size())) != st[p::kRegCfgActiveCrc - cs.first])
        throw LinkError("the configuration read back does not match the unit's active CRC (changed while read?)");
    return img;
}

CommitOutcome RegisterLink::write_configuration(const std::vector<uint16_t>& image) {
    CommitOutcome out;
    if (image.size() != p::kConfigImageWords) {
        out.reason = "the image has " + std::to_string(image.size()) + " words, this schema " +
                     std::to_string(p::kConfigImageWords);
        return out;
    }
    size_t at = 0;
    for (uint8_t bi : p::kConfigImageBlocks) {
        const p::BlockInfo& b = block(bi);
        for (uint16_t off = 0; off < b.words; off += 120) {
            const auto n = static_cast<uint16_t>(std::min<int>(120, b.words - off));
            write(static_cast<uint16_t>(b.first + off), n, image.data() + at + off);
        }
        at += b.words;
    }
    const uint16_t c[2] = {p::crc16_modbus(image.data(), static_cast<uint16_t>(image.size())),
                           p::config_command::kCommit};
    std::string failure;
    try {
        write(p::kRegCfgCrc, 2, c);
    } catch (const LinkError& e) {
        failure = e.what();
    }
    const p::BlockInfo& cs = block(p::kBlockConfigStatus);
    std::vector<uint16_t> st(cs.words);
    read(kReadHolding, cs.first, cs.words, st.data());
    const uint16_t state = st[p::kRegCfgState - cs.first];
    out.generation = u32_at(st.data(), cs.first, p::kRegCfgGeneration);
    out.ok = failure.empty() && state == p::config_state::kActive && st[p::kRegCfgActiveCrc - cs.first] == c[0];
    if (!out.ok)
        out.reason =
            "commit " + name_or(p::config_state::name(state), state) + (failure.empty() ? "" : " (" + failure + ")");
    return out;
}

CommitOutcome RegisterLink::factory_reset() {
    CommitOutcome out;
    const uint16_t f[2] = {0, p::config_command::kFactory};
    write(p::kRegCfgCrc, 2, f);  // the unit stages its own defaults (its address kept)
    const p::BlockInfo& cs = block(p::kBlockConfigStatus);
    std::vector<uint16_t> st(cs.words);
    read(kReadHolding, cs.first, cs.words, st.data());
    const uint16_t c[2] = {st[p::kRegCfgStagedCrc - cs.first], p::config_command::kCommit};
    std::string failure;
    try {
        write(p::kRegCfgCrc, 2, c);
    } catch (const LinkError& e) {
        failure = e.what();
    }
    read(kReadHolding, cs.first, cs.words, st.data());
    const uint16_t state = st[p::kRegCfgState - cs.first];
    out.generation = u32_at(st.data(), cs.first, p::kRegCfgGeneration);
    out.ok = failure.empty() && state == p::config_state::kActive;
    if (!out.ok)
        out.reason = "factory reset " + name_or(p::config_state::name(state), state) +
                     (failure.empty() ? "" : " (" + failure + ")");
    return out;
}

bool RegisterLink::read_learned(float& after_s, uint16_t& after_n, float& after_var_s2) {
    const p::BlockInfo& b = block(p::kBlockLearned);
    std::vector<uint16_t> w(b.words);
    read(kReadHolding, b.first, b.words, w.data());
    after_s = f32_at(w.data(), b.first, p::kRegLrnAfterS);
    after_n = w[p::kRegLrnAfterN - b.first];
    after_var_s2 = f32_at(w.data(), b.first, p::kRegLrnAfterVarS2);
    return true;
}

}  // namespace feeder::commission
