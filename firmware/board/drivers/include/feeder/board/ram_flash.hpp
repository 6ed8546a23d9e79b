// RAM stand-in for the F103 flash: erase and program rules, erase counts, and power cuts on cue.
#pragma once
#include <stdint.h>
#include <string.h>

#include "feeder/board/flash_journal.hpp"

namespace feeder::board {

// Every erase and every half-word program is one "operation". power_cut_after(k) lets k more
// operations happen and then drops power: that operation and all later ones fail without
// touching the memory, as if the chip had stopped, until restore_power() (the reboot).
template <uint16_t Pages>
class RamFlash final : public FlashDevice {
public:
    static constexpr uint32_t kBytes = Pages * kPageBytes;

    RamFlash() { memset(mem_, 0xFF, sizeof mem_); }
    uint16_t page_count() const override { return Pages; }

    bool erase_page(uint16_t page) override {
        if (page >= Pages || !step()) return false;
        memset(mem_ + page * kPageBytes, 0xFF, kPageBytes);
        ++erases_[page];
        return true;
    }
    bool program_halfword(uint32_t addr, uint16_t value) override {
        if (addr % 2 != 0 || addr + 2 > kBytes) {
            ++violations_;
            return false;
        }
        if (!step()) {
            half_program(addr, value);
            return false;
        }
        const uint16_t old = static_cast<uint16_t>(mem_[addr] | (mem_[addr + 1] << 8));
        // The F103 programs only an erased half-word (or writes 0x0000 over anything).
        if (old != 0xFFFF && value != 0) {
            ++violations_;
            return false;
        }
        mem_[addr] = static_cast<uint8_t>(value & 0xFF);
        mem_[addr + 1] = static_cast<uint8_t>(value >> 8);
        ++programs_;
        return true;
    }
    void read(uint32_t addr, void* buf, uint32_t n_bytes) const override {
        if (addr >= kBytes) {
            memset(buf, 0xFF, n_bytes);
            return;
        }
        const uint32_t n = (addr + n_bytes > kBytes) ? kBytes - addr : n_bytes;
        memcpy(buf, mem_ + addr, n);
        if (n < n_bytes) memset(static_cast<uint8_t*>(buf) + n, 0xFF, n_bytes - n);
    }

    void power_cut_after(uint32_t ops) {
        budget_ = static_cast<int64_t>(ops);
        torn_ = false;
    }
    void restore_power() { budget_ = -1; }
    // The program the cut interrupts leaves the bits in `unprogrammed_mask` erased and the
    // others programmed, as a half-word whose programming pulse was cut short (0: clean cut).
    void tear_with(uint16_t unprogrammed_mask) { tear_mask_ = unprogrammed_mask; }
    bool powered() const { return budget_ != 0; }
    uint32_t erase_count(uint16_t page) const { return erases_[page]; }
    uint32_t programs() const { return programs_; }
    uint32_t ops() const { return ops_; }                // operations that happened
    uint32_t violations() const { return violations_; }  // programs over written cells, odd addresses
    uint8_t* raw() { return mem_; }

private:
    void half_program(uint32_t addr, uint16_t value) {
        if (tear_mask_ == 0 || torn_) return;
        torn_ = true;  // only the one operation in flight when the power went
        const uint16_t old = static_cast<uint16_t>(mem_[addr] | (mem_[addr + 1] << 8));
        if (old != 0xFFFF) return;
        const uint16_t v = static_cast<uint16_t>(value | tear_mask_);
        mem_[addr] = static_cast<uint8_t>(v & 0xFF);
        mem_[addr + 1] = static_cast<uint8_t>(v >> 8);
    }
    bool step() {
        if (budget_ == 0) return false;
        if (budget_ > 0) --budget_;
        ++ops_;
        return true;
    }
    uint8_t mem_[kBytes];
    uint32_t erases_[Pages] = {};
    uint32_t programs_ = 0, ops_ = 0, violations_ = 0;
    int64_t budget_ = -1;  // -1: power stays on
    uint16_t tear_mask_ = 0;
    bool torn_ = false;
};

}  // namespace feeder::board
