// Register bank of the dispenser: identify, live state, dose command, journal window, sample batches, identification profile, unit and broadcast commands, staged configuration.
#include "feeder/modbus_bank.hpp"

#include <math.h>
#include <string.h>

#include <new>
#include <type_traits>

namespace feeder {

namespace p = proto;

namespace {

// The staged configuration image (DispenserRegisters::kConfigWords): its layout, encode and decode are generated
// in feeder/proto/config_image.hpp.
constexpr uint16_t max_block_words() {
    uint16_t m = 0;
    for (size_t i = 0; i < p::kBlockCount; ++i) m = p::kBlocks[i].words > m ? p::kBlocks[i].words : m;
    return m;
}
constexpr uint16_t kMaxBlockWords = max_block_words();
static_assert(kMaxBlockWords <= p::kMaxReadWords, "a block fits one read");
static_assert(Journal::kCapacity == static_cast<int>(p::kJournalCapacity), "journal capacity as in the schema");
static_assert(SampleRecorder::kCapacity == p::kSampleCapacity, "recorder capacity as in the schema");
constexpr uint16_t kBatch = static_cast<uint16_t>(p::kSampleBatchCapacity);
static_assert(kBatch == p::kRegSmpBLoadCountsCount && kBatch == p::kRegSmpBErrorMgCount &&
                  kBatch == p::kRegSmpBDutyCount && kBatch == p::kRegSmpBGyroZCount,
              "every batch array holds one batch");
static_assert(static_cast<int>(IdentState::kAborted) == p::ident_state::kAborted, "ident_state");
static_assert(static_cast<int>(IdentPhase::kFinished) == p::ident_phase::kFinished, "ident_phase");
static_assert(kPaperCoeffs == p::kRegPaperCCount && kBestCoeffs == p::kRegBestPCount, "calibration arrays");
static_assert(kFuzzySets == p::kRegFuzzyInCenterGCount && p::kRegStrTheta0Count == 4, "controller arrays");
// the firmware enumerations carry the wire values
static_assert(static_cast<int>(DoseState::kRecover) == p::dose_state::kRecover, "dose_state");
static_assert(static_cast<int>(DoseStatus::kFailed) == p::dose_status::kFailed, "dose_status");
static_assert(static_cast<int>(FaultCode::kOverfill) == p::fault_code::kOverfill, "fault_code");
static_assert(static_cast<int>(StartResult::kNotReady) == p::start_result::kNotReady, "start_result");
static_assert(static_cast<int>(ControllerKind::kStr) == p::controller::kStr, "controller");
static_assert(static_cast<int>(Pipeline::kUncompensated) == p::pipeline::kUncompensated, "pipeline");

// ---- image access by register address (the generated feeder/proto/config_image.hpp encodes and decodes it whole)
uint16_t get_u16(const uint16_t* img, uint16_t addr) { return img[p::config_image_word(addr)]; }
int32_t get_i32(const uint16_t* img, uint16_t addr) {
    const uint16_t* w = img + p::config_image_word(addr);
    return static_cast<int32_t>(p::join32(w[0], w[1]));
}
uint32_t get_bits(const uint16_t* img, uint16_t addr) {
    const uint16_t* w = img + p::config_image_word(addr);
    return p::join32(w[0], w[1]);
}

// Image -> the AppConfig fields the schema carries; everything else in `c` is left as it was
// (tick rates, learned after-flow count).
void decode(const uint16_t* img, AppConfig& c) {
    p::decode_config(img, c);
    // controllers[] is indexed by kind: a unit that starts from factory defaults (boot from
    // flash) would otherwise run the P law whatever controller a dose asks for
    for (int k = 0; k < 3; ++k) c.dose.controllers[k].kind = static_cast<ControllerKind>(k);
}

// The app as it was before a commit or an adoption, to put back exactly when the flash write
// fails or the image is refused. One copy for the process: both uses are synchronous, within
// one call; static because 708 B would not fit next to apply()'s AppConfig on the 3 KB stack.
// Raw .bss storage made an AppConfig at first use: as a plain global its default member
// initialisers would put all 708 B in .data as well (a flash copy on top of the RAM). Made by
// copying kFactoryConfig's bytes, not by its copy constructor: the compiler turns a copy of that
// constant into 408 B of immediate stores on the chip, a memcpy from flash costs a call (an
// AppConfig is trivially copyable, so its bytes are the object).
static_assert(std::is_trivially_copyable<AppConfig>::value, "before_cfg() copies an AppConfig as bytes");
alignas(AppConfig) uint8_t g_before_storage[sizeof(AppConfig)];
AppConfig* g_before_ptr = nullptr;
AppConfig& before_cfg() {
    if (g_before_ptr == nullptr) {
        memcpy(g_before_storage, &kFactoryConfig, sizeof(AppConfig));
        g_before_ptr = reinterpret_cast<AppConfig*>(g_before_storage);
    }
    return *g_before_ptr;
}
bool g_before_ok = false;

uint16_t image_crc(const uint16_t* img) { return p::crc16_modbus(img, DispenserRegisters::kConfigWords); }

// Separate frame so its 332 B DoseController is not on the stack together with the commit's
// AppConfig (the MCU has a 2 KB stack).
__attribute__((noinline)) bool controller_accepts(const ControllerConfig& c) {
    DoseController probe;
    return probe.configure(c);
}

// The defaults from flash (kFactoryConfig): no 704 B copy in write_holding's frame.
void stage_factory(uint16_t address, uint16_t* img) {
    const AppConfig& defaults = kFactoryConfig;
    p::ConfigImageOnly u{};  // the schema's defaults
    u.modbus_address = address;
    p::encode_config(u, defaults.pipeline, defaults.dose, defaults.estimator, img);
}

// The defaults from flash (kFactoryConfig), as stage_factory.
void unconfigure(DispenserApp& app) { app.restore(kFactoryConfig, false); }

// ---- block words
void put32(uint16_t* w, uint16_t i, uint32_t v) {
    w[i] = p::high16(v);
    w[i + 1] = p::low16(v);
}
// a float quantity in the integer unit of a register, saturated to [lo, hi]
int32_t sat(float v, float lo, float hi) {
    if (!(v >= lo)) v = lo;
    if (v > hi) v = hi;
    return static_cast<int32_t>(lroundf(v));
}

}  // namespace

DispenserRegisters::DispenserRegisters(DispenserApp& app, const UnitIdentity& id)
    : app_(app),
      serial_(id.serial),
      boot_count_(id.boot_count),
      fw_{id.fw_major, id.fw_minor, id.fw_patch},
      hw_revision_(id.hw_revision) {
    // The running configuration becomes the active image (on the board it will come from flash).
    p::ConfigImageOnly u{};  // the schema's defaults
    u.modbus_address = id.unit_id;
    // p::encode_config is only called here and for factory defaults: from then on the image is the
    // truth and AppConfig is derived from it.
    p::encode_config(u, app_.estimator().pipeline(), app_.dose().config(), app_.estimator().config(), active_);
    memcpy(staged_, active_, sizeof staged_);
    active_crc_ = image_crc(active_);
    seen_finished_ = app_.dose().finished_doses();
}

uint8_t DispenserRegisters::modbus_address() const {
    return static_cast<uint8_t>(get_u16(active_, p::kRegModbusAddress));
}

uint32_t DispenserRegisters::time_s() const { return synced_ ? app_.uptime_s() + time_offset_s_ : 0; }

int32_t DispenserRegisters::hopper_mg() const {
    if (hopper_base_mg_ < 0) return -1;
    int32_t h = hopper_base_mg_;
    const JournalEntry* e = app_.dose().journal().recent(0);
    if (e != nullptr && e->status == static_cast<uint8_t>(DoseStatus::kRunning))
        h -= sat(app_.dose().delivered_g() * 1000.0f, 0.0f, 5.0e7f) - hopper_dose_offset_mg_;
    return h < 0 ? 0 : h;
}

void DispenserRegisters::tick() {
    const uint32_t f = app_.dose().finished_doses();
    if (f == seen_finished_) return;
    // at most one dose ends per tick; a missed tick only loses the earlier one's figure
    seen_finished_ = f;
    const JournalEntry* e = app_.dose().last_result();
    if (hopper_base_mg_ >= 0 && e != nullptr) {
        const int32_t d = (e->delivered_mg > 0 ? e->delivered_mg : 0) - hopper_dose_offset_mg_;
        hopper_base_mg_ = hopper_base_mg_ > d ? hopper_base_mg_ - d : 0;
    }
    hopper_dose_offset_mg_ = 0;
}

// ---------------------------------------------------------------- reads
uint8_t DispenserRegisters::read_input(uint16_t addr, uint16_t count, uint16_t* out) {
    return read(p::kInput, addr, count, out);
}
uint8_t DispenserRegisters::read_holding(uint16_t addr, uint16_t count, uint16_t* out) {
    return read(p::kHolding, addr, count, out);
}

uint8_t DispenserRegisters::read(uint8_t table, uint16_t addr, uint16_t count, uint16_t* out) {
    const uint8_t ex = p::check_read(table, addr, count);
    if (ex != p::kExNone) return ex;
    // Whole blocks are built and the requested part copied: a 32-bit value and the values of
    // one block come from the same instant.
    uint32_t a = addr;
    const uint32_t end = static_cast<uint32_t>(addr) + count;
    while (a < end) {
        const p::RegisterInfo* r = p::find_register(table, static_cast<uint16_t>(a));
        if (r == nullptr) return kMbIllegalDataAddress;  // not after check_read
        const p::BlockInfo& b = p::kBlocks[r->block];
        uint16_t w[kMaxBlockWords];
        fill(r->block, w);
        const uint32_t stop =
            end < static_cast<uint32_t>(b.first) + b.words ? end : static_cast<uint32_t>(b.first) + b.words;
        // a whole batch read takes the batch: the cursor moves past what it returned (a partial
        // read only looks), so a master pulls with one request per batch
        if (r->block == p::kBlockSampleBatch && a == b.first && stop == static_cast<uint32_t>(b.first) + b.words)
            smp_select_ = p::join32(w[p::kRegSmpBFirst - b.first], w[p::kRegSmpBFirst - b.first + 1]) +
                          w[p::kRegSmpBCount - b.first];
        for (; a < stop; ++a) out[a - addr] = w[a - b.first];
    }
    return kMbOk;
}

void DispenserRegisters::fill(uint8_t block, uint16_t* w) const {
    const p::BlockInfo& b = p::kBlocks[block];
    memset(w, 0, b.words * sizeof(uint16_t));  // write-only blocks read as 0
    const Journal& j = app_.dose().journal();
    switch (block) {
        case p::kBlockIdentify:
            w[p::kRegIdVendor] = static_cast<uint16_t>(p::kVendorId);
            w[p::kRegIdModel] = static_cast<uint16_t>(p::kModelId);
            w[p::kRegIdHwRevision] = hw_revision_;
            w[p::kRegIdFwMajor] = fw_[0];
            w[p::kRegIdFwMinor] = fw_[1];
            w[p::kRegIdFwPatch] = fw_[2];
            w[p::kRegIdProtocolVersion] = p::kSchemaVersion;
            put32(w, p::kRegIdSchemaHash, p::kSchemaHash);
            w[p::kRegIdUnitId] = modbus_address();
            put32(w, p::kRegIdSerial, serial_);
            w[p::kRegIdJournalCapacity] = static_cast<uint16_t>(Journal::kCapacity);
            w[p::kRegIdSampleCapacity] = SampleRecorder::kCapacity;
            break;
        case p::kBlockLiveState: fill_live(w); break;
        case p::kBlockConfigStatus:
            w[p::kRegCfgState - b.first] = cfg_state_;
            put32(w, p::kRegCfgGeneration - b.first, cfg_generation_);
            w[p::kRegCfgActiveCrc - b.first] = active_crc_;
            w[p::kRegCfgStagedCrc - b.first] = image_crc(staged_);
            break;
        case p::kBlockConfigUnit:
        case p::kBlockConfigDose:
        case p::kBlockConfigController:
        case p::kBlockConfigCalibration:
            // reads return the staged copy; it equals the active one until a write
            memcpy(w, staged_ + p::config_image_word(b.first), b.words * sizeof(uint16_t));
            break;
        case p::kBlockDoseResult:
            put32(w, p::kRegResDoseId - b.first, res_dose_id_);
            w[p::kRegResResult - b.first] = res_result_;
            break;
        case p::kBlockJournalSelect: w[0] = jrn_select_; break;
        case p::kBlockJournalStatus:
            w[p::kRegJrnCount - b.first] = j.count;
            put32(w, p::kRegJrnNewestSequence - b.first, j.count > 0 ? j.sequence : 0);
            break;
        case p::kBlockJournalEntry: fill_journal_entry(w); break;
        case p::kBlockSampleSelect: put32(w, 0, smp_select_); break;
        case p::kBlockSampleStatus: {
            const SampleRecorder& rec = app_.recorder();
            w[p::kRegSmpState - b.first] = rec.recording() ? p::sample_state::kRecording : p::sample_state::kIdle;
            put32(w, p::kRegSmpFirst - b.first, rec.first());
            put32(w, p::kRegSmpNext - b.first, rec.next());
            put32(w, p::kRegSmpStartTick - b.first, rec.start_tick());
            w[p::kRegSmpPeriodTicks - b.first] = rec.period_ticks();
            break;
        }
        case p::kBlockSampleBatch: fill_batch(w); break;
        case p::kBlockIdentProfile: {
            const IdentParams& ip = app_.ident().params();
            const uint16_t o = b.first;
            w[p::kRegIdpBaselineDs - o] = ip.baseline_ds;
            w[p::kRegIdpStepDuty - o] = ip.step_duty_cp;
            w[p::kRegIdpStepDs - o] = ip.step_ds;
            w[p::kRegIdpRestDs - o] = ip.rest_ds;
            w[p::kRegIdpPulses - o] = ip.pulses;
            w[p::kRegIdpPulseOnDs - o] = ip.pulse_on_ds;
            w[p::kRegIdpPulseOffDs - o] = ip.pulse_off_ds;
            w[p::kRegIdpRampStepDuty - o] = ip.ramp_step_cp;
            w[p::kRegIdpRampHoldDs - o] = ip.ramp_hold_ds;
            w[p::kRegIdpRampMaxDuty - o] = ip.ramp_max_cp;
            w[p::kRegIdpMaxS - o] = ip.max_s;
            put32(w, p::kRegIdpMaxMassMg - o, static_cast<uint32_t>(ip.max_mass_mg));
            break;
        }
        case p::kBlockIdentStatus: {
            const IdentProfile& id = app_.ident();
            const uint16_t o = b.first;
            w[p::kRegIdsState - o] = static_cast<uint16_t>(id.state());
            w[p::kRegIdsPhase - o] = static_cast<uint16_t>(id.phase());
            w[p::kRegIdsReason - o] = static_cast<uint16_t>(id.reason());
            w[p::kRegIdsResult - o] = ids_result_;
            const float ds = static_cast<float>(id.elapsed_ticks()) * 10.0f / id.tick_hz();
            put32(w, p::kRegIdsElapsedDs - o, static_cast<uint32_t>(lroundf(ds)));
            w[p::kRegIdsMovedDuty - o] = id.moved_duty_cp();
            put32(w, p::kRegIdsStartMassMg - o,
                  static_cast<uint32_t>(sat(id.start_mass_g() * 1000.0f, -1.0e6f, 5.0e7f)));
            break;
        }
        case p::kBlockLearned: {
            const DoseCycle& d = app_.dose();
            const uint16_t o = b.first;
            put32(w, p::kRegLrnAfterS - o, p::f32_to_bits(d.after_s()));
            put32(w, p::kRegLrnAfterVarS2 - o, p::f32_to_bits(d.after_var_s2()));
            w[p::kRegLrnAfterN - o] = d.after_n();
            put32(w, p::kRegLrnGeneration - o, cfg_generation_);
            break;
        }
        case p::kBlockUpdateStatus:
            // the application answers: no transfer here, the slot is valid (it runs)
            w[p::kRegUpsMode - b.first] = p::update_mode::kApplication;
            w[p::kRegUpsStatus - b.first] = upd_status_;
            w[p::kRegUpsAppCheck - b.first] = p::app_check::kOk;
            break;
        // the rest is write-only blocks
        default: break;
    }
}

void DispenserRegisters::fill_live(uint16_t* w) const {
    const uint16_t o = p::kBlocks[p::kBlockLiveState].first;
    const DoseCycle& d = app_.dose();
    const MassEstimate& est = app_.estimate();
    const SensorSample& s = app_.last_sample();
    const JournalEntry* last = d.journal().recent(0);  // the running dose's entry while it runs
    const bool running = last != nullptr && last->status == static_cast<uint8_t>(DoseStatus::kRunning);

    uint16_t mode = p::unit_mode::kReady;
    if (!app_.ok())
        mode = p::unit_mode::kNotConfigured;
    else if (d.busy())
        mode = p::unit_mode::kDosing;
    else if (app_.recorder().recording())
        mode = p::unit_mode::kRecording;  // a recording outside a dose (the profile's included)
    else if (last != nullptr && last->status == static_cast<uint8_t>(DoseStatus::kAborted) &&
             last->fault == static_cast<uint8_t>(FaultCode::kStopped))
        mode = p::unit_mode::kStopped;
    w[p::kRegMode - o] = mode;
    w[p::kRegDoseState - o] = static_cast<uint16_t>(d.state());
    // Bits 1..11 (faults active now) are not tracked by the firmware: it keeps the last fault
    // (last_fault) only, so they read 0. The unit conditions are known.
    uint32_t bits = 0;
    if (!app_.ok()) bits |= p::fault_bits::kConfigInvalid;
    if (!synced_) bits |= p::fault_bits::kTimeUnsynced;
    w[p::kRegFaultBits - o] = static_cast<uint16_t>(bits);
    w[p::kRegLastFault - o] = static_cast<uint16_t>(d.last_fault());
    put32(w, p::kRegMassRawMg - o, static_cast<uint32_t>(sat(est.raw_g * 1000.0f, -1.0e6f, 5.0e7f)));
    put32(w, p::kRegMassFilteredMg - o, static_cast<uint32_t>(sat(est.mass_g * 1000.0f, -1.0e6f, 5.0e7f)));
    w[p::kRegMassSigmaMg - o] = static_cast<uint16_t>(sat(est.sigma_g * 1000.0f, 0.0f, 65535.0f));
    put32(w, p::kRegFlowMgS - o, static_cast<uint32_t>(sat(est.flow_g_s * 1000.0f, -1.0e6f, 1.0e6f)));
    put32(w, p::kRegHopperMg - o, static_cast<uint32_t>(hopper_mg()));
    w[p::kRegDuty - o] = static_cast<uint16_t>(sat(app_.duty() * 10000.0f, 0.0f, 10000.0f));
    w[p::kRegPitch - o] = static_cast<uint16_t>(static_cast<int16_t>(sat(s.pitch_rad * 10000.0f, -31416.0f, 31416.0f)));
    w[p::kRegRoll - o] = static_cast<uint16_t>(static_cast<int16_t>(sat(s.roll_rad * 10000.0f, -31416.0f, 31416.0f)));

    // the running dose, or the last one when idle
    uint32_t id = 0, elapsed_ds = 0;
    int32_t target = 0, delivered = 0;
    uint16_t status = p::dose_status::kNone;
    if (last != nullptr) {
        id = last->dose_id;
        status = last->status;
        target = last->target_mg;
        if (running) {
            delivered = sat(d.delivered_g() * 1000.0f, -1.0e6f, 5.0e7f);
            elapsed_ds = static_cast<uint32_t>(lroundf(static_cast<float>(d.dose_ticks()) * 10.0f / app_.tick_hz()));
        } else {
            delivered = last->delivered_mg;
            elapsed_ds = last->duration_ds;
        }
    }
    put32(w, p::kRegDoseId - o, id);
    w[p::kRegDoseStatus - o] = status;
    put32(w, p::kRegDoseTargetMg - o, static_cast<uint32_t>(target));
    put32(w, p::kRegDoseDeliveredMg - o, static_cast<uint32_t>(delivered));
    const float progress = target > 0 ? static_cast<float>(delivered) / static_cast<float>(target) * 10000.0f : 0.0f;
    w[p::kRegDoseProgress - o] = static_cast<uint16_t>(sat(progress, 0.0f, 10000.0f));
    put32(w, p::kRegDoseElapsedDs - o, elapsed_ds);
    put32(w, p::kRegDosesFinished - o, d.finished_doses());
    put32(w, p::kRegJournalSequence - o, d.journal().count > 0 ? d.journal().sequence : 0);
    put32(w, p::kRegLoadCounts - o, static_cast<uint32_t>(s.load_counts));
    put32(w, p::kRegEncoderCounts - o, s.encoder_counts);
    put32(w, p::kRegUptimeS - o, app_.uptime_s());
    put32(w, p::kRegTimeS - o, time_s());
    w[p::kRegBootCount - o] = boot_count_;
    if (link_ != nullptr) {
        const RtuCounters& c = link_->counters();
        put32(w, p::kRegBusFrames - o, c.frames_ok - base_frames_);
        put32(w, p::kRegBusCrcErrors - o, c.crc_errors - base_crc_);
        put32(w, p::kRegBusExceptions - o, c.exceptions_sent - base_exceptions_);
    }
}

void DispenserRegisters::fill_batch(uint16_t* w) const {
    const uint16_t o = p::kBlocks[p::kBlockSampleBatch].first;
    const SampleRecorder& rec = app_.recorder();
    // from the cursor, or from the oldest held when the cursor's samples were overwritten
    const uint32_t from = smp_select_ < rec.first() ? rec.first() : smp_select_;
    uint16_t n = 0;
    for (; n < kBatch; ++n) {
        const CompactSample* c = rec.at(from + n);
        if (c == nullptr) break;
        put32(w, static_cast<uint16_t>(p::kRegSmpBLoadCounts - o + 2 * n), static_cast<uint32_t>(c->load_counts));
        w[p::kRegSmpBPitch - o + n] = static_cast<uint16_t>(c->pitch_e4);
        w[p::kRegSmpBRoll - o + n] = static_cast<uint16_t>(c->roll_e4);
        w[p::kRegSmpBGyroX - o + n] = static_cast<uint16_t>(c->gyro_e3[0]);
        w[p::kRegSmpBGyroY - o + n] = static_cast<uint16_t>(c->gyro_e3[1]);
        w[p::kRegSmpBGyroZ - o + n] = static_cast<uint16_t>(c->gyro_e3[2]);
        w[p::kRegSmpBAccelX - o + n] = static_cast<uint16_t>(c->accel_e3[0]);
        w[p::kRegSmpBAccelY - o + n] = static_cast<uint16_t>(c->accel_e3[1]);
        w[p::kRegSmpBAccelZ - o + n] = static_cast<uint16_t>(c->accel_e3[2]);
        w[p::kRegSmpBEncoder - o + n] = c->encoder_low;
        w[p::kRegSmpBDuty - o + n] = c->duty_cp();
        w[p::kRegSmpBFresh - o + n] = c->fresh();
        put32(w, static_cast<uint16_t>(p::kRegSmpBErrorMg - o + 2 * n), static_cast<uint32_t>(c->error_mg));
    }
    put32(w, p::kRegSmpBFirst - o, from);
    w[p::kRegSmpBCount - o] = n;
}

void DispenserRegisters::fill_journal_entry(uint16_t* w) const {
    const uint16_t o = p::kBlocks[p::kBlockJournalEntry].first;
    const Journal& j = app_.dose().journal();
    const JournalEntry* e = j.recent(jrn_select_);
    if (e == nullptr) return;  // empty slot: sequence 0
    // Journal::sequence counts appends, so the entry i places before the newest is sequence - i
    put32(w, p::kRegJrnSequence - o, j.sequence - jrn_select_);
    put32(w, p::kRegJrnDoseId - o, e->dose_id);
    put32(w, p::kRegJrnTargetMg - o, static_cast<uint32_t>(e->target_mg));
    put32(w, p::kRegJrnDeliveredMg - o, static_cast<uint32_t>(e->delivered_mg));
    w[p::kRegJrnStatus - o] = e->status;
    w[p::kRegJrnFault - o] = e->fault;
    w[p::kRegJrnController - o] = e->controller;
    w[p::kRegJrnCycles - o] = e->cycles;
    put32(w, p::kRegJrnStartS - o, e->start_s);
    put32(w, p::kRegJrnDurationDs - o, e->duration_ds);
}

// ---------------------------------------------------------------- writes
uint8_t DispenserRegisters::write_holding(uint16_t addr, uint16_t count, const uint16_t* v, bool broadcast) {
    // address 0: only the broadcast blocks act; anything else is ignored (no reply either way)
    if (broadcast && !p::broadcast_allowed(addr)) return kMbOk;
    const uint8_t ex = p::check_write(addr, count);
    if (ex != p::kExNone) return ex;
    // every value checked before anything changes: a refused request changes nothing
    for (uint16_t i = 0; i < count;) {
        const p::RegisterInfo* r = p::find_holding(static_cast<uint16_t>(addr + i));
        if (!p::valid_value(*r, v + i)) return kMbIllegalDataValue;
        i = static_cast<uint16_t>(i + r->words);
    }
    const p::RegisterInfo* first = p::find_holding(addr);
    const uint8_t block = first->block;
    const p::BlockInfo& b = p::kBlocks[block];
    if (static_cast<uint32_t>(addr) + count > static_cast<uint32_t>(b.first) + b.words)
        return kMbIllegalDataAddress;  // one request, one block (no two writable blocks touch today)

    switch (block) {
        case p::kBlockConfigCommit: {
            // atomic: check_write made it the whole block, crc then command
            const uint16_t crc = v[p::kRegCfgCrc - addr];
            const uint16_t cmd = v[p::kRegCfgCommand - addr];
            if (cmd == p::config_command::kCommit) return commit(crc);
            if (cmd == p::config_command::kDiscard) {
                memcpy(staged_, active_, sizeof staged_);
                cfg_state_ = p::config_state::kActive;
                factory_staged_ = false;
            } else {  // factory: the firmware's own defaults; the address stays so the unit stays reachable
                stage_factory(modbus_address(), staged_);
                cfg_state_ = p::config_state::kStaged;
                factory_staged_ = true;
            }
            return kMbOk;
        }
        case p::kBlockConfigUnit:
        case p::kBlockConfigDose:
        case p::kBlockConfigController:
        case p::kBlockConfigCalibration:
            memcpy(staged_ + p::config_image_word(addr), v, count * sizeof(uint16_t));
            cfg_state_ = p::config_state::kStaged;
            factory_staged_ = false;
            return kMbOk;
        case p::kBlockDoseCommand: {
            DoseCommand c;
            c.dose_id = p::join32(v[0], v[1]);
            c.target_mg = static_cast<int32_t>(p::join32(v[2], v[3]));
            c.controller = static_cast<ControllerKind>(v[p::kRegCmdController - p::kRegCmdDoseId]);
            c.auto_release = (v[p::kRegCmdFlags - p::kRegCmdDoseId] & p::dose_flags::kAutoRelease) != 0;
            // the journal refuses an id it has seen (duplicate), so a retried command is safe
            res_result_ = static_cast<uint8_t>(app_.start_dose(c, start_time_s()));
            res_dose_id_ = c.dose_id;
            return kMbOk;
        }
        case p::kBlockUnitControl:
            switch (v[0]) {
                case p::unit_command::kStop: app_.stop_all(); break;
                case p::unit_command::kRelease:
                    // the schema allows it only while idle; say so instead of doing nothing silently
                    if (!app_.release()) return kMbServerBusy;
                    break;
                case p::unit_command::kHopperRefilled: {
                    const int32_t full = get_i32(active_, p::kRegHopperFullMg);
                    hopper_base_mg_ = full > 0 ? full : -1;
                    const JournalEntry* e = app_.dose().journal().recent(0);
                    const bool running = e != nullptr && e->status == static_cast<uint8_t>(DoseStatus::kRunning);
                    hopper_dose_offset_mg_ = running ? sat(app_.dose().delivered_g() * 1000.0f, 0.0f, 5.0e7f) : 0;
                    break;
                }
                case p::unit_command::kIdentifyProfile:
                    // the answer is kept for ids_result; a refusal is also an exception, as for release
                    ids_result_ = static_cast<uint8_t>(app_.start_ident());
                    if (ids_result_ != static_cast<uint8_t>(StartResult::kAccepted)) return kMbServerBusy;
                    break;
                case p::unit_command::kClearCounters:
                    if (link_ != nullptr) {
                        base_frames_ = link_->counters().frames_ok;
                        base_crc_ = link_->counters().crc_errors;
                        base_exceptions_ = link_->counters().exceptions_sent;
                    }
                    break;
                default: break;  // not reached: valid_value() checked the key
            }
            return kMbOk;
        case p::kBlockJournalSelect: jrn_select_ = v[0]; return kMbOk;
        case p::kBlockSampleControl:
            // the profile owns the recorder while it runs: the master is told, nothing changes
            if (app_.ident().running()) return kMbServerBusy;
            if (v[0] == p::sample_command::kStart) {
                app_.start_recording(get_u16(active_, p::kRegSamplePeriodTicks));
                smp_select_ = 0;
            } else if (v[0] == p::sample_command::kStop) {
                app_.stop_recording();
            } else {
                app_.clear_recording();
                smp_select_ = 0;
            }
            return kMbOk;
        case p::kBlockSampleSelect: smp_select_ = p::join32(v[0], v[1]); return kMbOk;
        case p::kBlockIdentProfile: {
            if (app_.ident().running()) return kMbServerBusy;  // a profile runs with what it started with
            // written in part or whole: the block's words as they are now, the request over them
            uint16_t w[p::kRegIdpMaxMassMg + 2 - p::kRegIdpBaselineDs];
            fill(p::kBlockIdentProfile, w);
            for (uint16_t i = 0; i < count; ++i) w[addr - b.first + i] = v[i];
            const uint16_t o = b.first;
            IdentParams ip;
            ip.baseline_ds = w[p::kRegIdpBaselineDs - o];
            ip.step_duty_cp = w[p::kRegIdpStepDuty - o];
            ip.step_ds = w[p::kRegIdpStepDs - o];
            ip.rest_ds = w[p::kRegIdpRestDs - o];
            ip.pulses = w[p::kRegIdpPulses - o];
            ip.pulse_on_ds = w[p::kRegIdpPulseOnDs - o];
            ip.pulse_off_ds = w[p::kRegIdpPulseOffDs - o];
            ip.ramp_step_cp = w[p::kRegIdpRampStepDuty - o];
            ip.ramp_hold_ds = w[p::kRegIdpRampHoldDs - o];
            ip.ramp_max_cp = w[p::kRegIdpRampMaxDuty - o];
            ip.max_s = w[p::kRegIdpMaxS - o];
            ip.max_mass_mg =
                static_cast<int32_t>(p::join32(w[p::kRegIdpMaxMassMg - o], w[p::kRegIdpMaxMassMg - o + 1]));
            app_.ident().set_params(ip);
            return kMbOk;
        }
        case p::kBlockBroadcastStop: app_.stop_all(); return kMbOk;
        case p::kBlockBroadcastTime:
            time_offset_s_ = p::join32(v[0], v[1]) - app_.uptime_s();
            synced_ = true;
            return kMbOk;
        case p::kBlockUpdateControl:
            // The transfer itself is the bootloader's (the image is written in place: the
            // application cannot overwrite itself), so the application only hands over. Never
            // in the middle of a dose, a recording or a profile: the motor would stop mid-run.
            if (v[0] == p::update_command::kEnterUpdate) {
                if (app_.busy() || app_.recorder().recording()) {
                    upd_status_ = p::update_status::kDoseRunning;
                    return kMbServerBusy;
                }
                update_requested_ = true;
            }
            upd_status_ = p::update_status::kOk;
            return kMbOk;
        case p::kBlockUpdateBegin:
        case p::kBlockUpdateBlock:
        case p::kBlockUpdateCommit:
            upd_status_ = p::update_status::kNotInUpdateMode;  // write enter_update first
            return kMbIllegalDataAddress;
        default: return kMbIllegalDataAddress;  // no other writable block
    }
}

// The factory's defaults committed as they are: the unit goes back to not configured (a
// commissioning that a blank unit aborted puts it back as it was), kept in flash like any commit
// so a reset comes back unconfigured too. The estimator refuses the defaults, which is the point.
uint8_t DispenserRegisters::commit_factory(uint16_t crc) {
    if (store_ != nullptr && !store_->save(staged_, kConfigWords, cfg_generation_ + 1)) {
        cfg_state_ = p::config_state::kFlashError;
        return kMbServerDeviceFailure;
    }
    unconfigure(app_);
    memcpy(active_, staged_, sizeof active_);
    active_crc_ = crc;
    ++cfg_generation_;
    cfg_state_ = p::config_state::kActive;
    factory_staged_ = false;
    return kMbOk;
}

uint8_t DispenserRegisters::commit(uint16_t crc) {
    if (app_.busy()) {
        cfg_state_ = p::config_state::kRejectedBusy;
        return kMbServerBusy;
    }
    if (crc != image_crc(staged_)) {
        cfg_state_ = p::config_state::kRejectedCrc;
        return kMbIllegalDataValue;
    }
    if (factory_staged_) return commit_factory(crc);
    if (store_ != nullptr) {
        app_.config(before_cfg());
        g_before_ok = app_.ok();
    }
    if (!apply(staged_)) {
        // Not in the schema's exception table (it names cfg_state for the outcome); 03 because
        // the values, taken as a set, are not acceptable.
        cfg_state_ = p::config_state::kRejectedValue;
        return kMbIllegalDataValue;
    }
    // Applied; now kept. A failed write puts the app back exactly as it was (learned
    // after-flow and an unconfigured state included), so what runs is what a reset comes back
    // with. Static: 708 B would not fit next to apply()'s frame on the 3 KB stack.
    if (store_ != nullptr) {
        if (!store_->save(staged_, kConfigWords, cfg_generation_ + 1)) {
            app_.restore(before_cfg(), g_before_ok);
            cfg_state_ = p::config_state::kFlashError;
            return kMbServerDeviceFailure;
        }
    }
    memcpy(active_, staged_, sizeof active_);
    active_crc_ = crc;
    ++cfg_generation_;
    cfg_state_ = p::config_state::kActive;
    return kMbOk;
}

bool DispenserRegisters::adopt_active(const uint16_t* image, uint32_t generation) {
    // The record passed its CRC, but it is checked as a master's write would be: every value
    // in its register's range (a default controller past the array, an address the slave
    // cannot take would otherwise be taken as they are).
    for (const p::ConfigField& f : p::kConfigFields)  // every register element of the image
        if (!p::valid_value(p::kHoldingRegisters[f.reg], image + f.image)) return false;
    const uint16_t addr = get_u16(image, p::kRegModbusAddress);
    if (addr < 1 || addr > 247) return false;
    app_.config(before_cfg());
    g_before_ok = app_.ok();
    if (app_.dose().busy() || !apply(image)) {
        app_.restore(before_cfg(), g_before_ok);
        return false;
    }
    memcpy(active_, image, sizeof active_);
    memcpy(staged_, image, sizeof staged_);
    active_crc_ = image_crc(active_);
    cfg_generation_ = generation;
    cfg_state_ = p::config_state::kActive;
    return true;
}

bool DispenserRegisters::apply(const uint16_t* img) {
    const uint16_t def = get_u16(img, p::kRegDefaultController);
    AppConfig c;
    c.estimator = app_.estimator().config();
    c.pipeline = app_.estimator().pipeline();
    c.dose = app_.dose().config();
    decode(img, c);
    c.dose.pipeline = c.pipeline;
    c.dose.tick_hz = c.estimator.tick_hz;
    // the after-flow learned dose by dose survives a commit that did not touch after_s
    if (get_bits(img, p::kRegAfterS) == get_bits(active_, p::kRegAfterS)) {
        c.dose.after_s = app_.dose().after_s();
        c.dose.after_n = app_.dose().after_n();
        c.dose.after_var_s2 = app_.dose().after_var_s2();
    } else if (get_bits(img, p::kRegAfterVarS2) == get_bits(active_, p::kRegAfterVarS2) &&
               get_u16(img, p::kRegAfterN) == get_u16(active_, p::kRegAfterN)) {
        c.dose.after_n = 0;
        c.dose.after_var_s2 = 0.0f;  // a value given by hand: learned afresh from it
    }
    // else a new after_s with a confidence given anew (after_var_s2, after_n): taken as given, so
    // a commissioning hands on what its trial doses learned
    // the controller the bridge uses by default must accept the set; the others are checked when
    // a dose starts with them (the dose then ends failed, answered bad_target)
    if (!controller_accepts(c.dose.controllers[def])) return false;
    return app_.reconfigure(c);
}

}  // namespace feeder
