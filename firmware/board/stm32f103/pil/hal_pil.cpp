// The board under QEMU (netduino2, STM32F205 model): the firmware image runs unchanged, its
// sensors and actuators go over USART3 to the host plant, Modbus over USART2 to the bridge.
//
// What QEMU 7.2's netduino2 models and what this board uses of it (checked with a probe image):
//   - USART2 (0x40004400, IRQ 38) and USART3 (0x40004800, IRQ 39): the same addresses, IRQs and
//     SR/DR/BRR/CR1 layout as on the F103, so the Modbus side is driven as on the chip. TX is
//     synchronous in QEMU (TXE/TC are set again at once); RX is flow-controlled by the model
//     (no overrun), one byte in DR until it is read.
//   - TIM2..TIM5 count a 1 GHz clock of virtual time. With `-icount shift=0` one instruction is
//     one nanosecond, so TIM2 (32 bits on the F2) at PSC 0 counts instructions: cycles().
//     TIM5 (32 bits) at PSC 999 is the microsecond clock; TIM3 gives the 10 Hz tick.
//   - No RCC, GPIO, I2C, IWDG or flash controller of the F103: clocks are not set up, the
//     RS-485 driver enable and the watchdog are no-ops, and the journal's flash pages are 16 KB
//     of the F205's SRAM beyond the F103's 20 KB (0x20010000), which the host preloads with
//     `-device loader`. None of this RAM is counted as the firmware's: on the chip it is flash.
//
// The plant exchange is clocked by the tick timer, not by the loop: TIM3's interrupt latches the
// motor driver's output (the last drive(), unless the dead-man cut it: board::MotorLease, as on
// the chip) and sends it to the plant, which steps one period and answers with the sensors that
// read_sensors() then takes. The plant so keeps time and sees the motor whatever the loop does,
// which is what lets a PIL test hang the loop and watch the belt stop.
//
// Test-only fault injection (this file is in the QEMU image only): a kHang frame from the plant
// makes read_sensors() spin for ever with interrupts enabled, a main loop stuck in a driver.
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "../chip/regs.hpp"
#include "feeder/board/hal.hpp"
#include "feeder/board/motor_lease.hpp"
#include "feeder/board/pil_link.hpp"

extern "C" {
extern uint32_t _ebss, _sstack, _estack;
extern const uint32_t kStackFill;
}

namespace feeder::hal {

namespace {

using namespace feeder::chip;  // the F103's register layouts: the F205 model shares them

UsartRegs& usart2() { return *USART2; }
UsartRegs& usart3() { return *USART3; }
TimRegs& tim2() { return *TIM2; }
TimRegs& tim3() { return *TIM3; }
// TIM5 is the F205's (32 bits, as TIM2 there); the F103C8 has none
TimRegs& tim5() { return *Periph<TimRegs, 0x40000C00>{}; }

constexpr uint32_t kTimerClockHz = 1000000000u;  // QEMU's stm32f2xx_timer: virtual ns
constexpr int kIrqTim3 = 29, kIrqUsart2 = 38;

// the journal's "flash": see the file comment
constexpr uintptr_t kStorageBase = 0x20010000u;

volatile bool g_tick = false;
volatile uint32_t g_missed = 0;

// Modbus RX ring: written by the USART2 ISR only (head), read by the main loop only (tail).
constexpr uint32_t kRing = 256;  // a whole RTU frame: QEMU delivers bytes faster than the baud rate
// two arrays, not an array of {byte, time}: that would pad every slot to 8 bytes
volatile uint8_t g_rx_byte[kRing];
volatile uint16_t g_rx_at_us[kRing];  // low 16 bits, as on the chip (feeder-fw's hal)
volatile uint32_t g_rx_head = 0, g_rx_tail = 0;
bool g_sent = false;
volatile uint32_t g_exchange = 0;  // numbers the TickMsg/sample pairs; the tick interrupt counts them
volatile bool g_link_up = false;   // booted() has sent its frame: the tick interrupt may use the link

// The motor driver's output as the plant gets it: set by drive(), cut by the tick interrupt
ActuatorCommand g_cmd{};
board::MotorLease g_lease;
TickReport g_report{};
SensorSample g_last{};
pil::FrameReader g_reader;

void enable_irq(int n) { NVIC->ISER[n / 32] = 1u << (n % 32); }

void link_send(const uint8_t* p, size_t n) {
    UsartRegs& u = usart3();
    for (size_t i = 0; i < n; ++i) {
        while ((u.SR & USART_SR_TXE) == 0) {}
        u.DR = p[i];
    }
}

class SramFlash final : public board::FlashDevice {
public:
    uint16_t page_count() const override { return kStoragePages; }
    bool erase_page(uint16_t page) override {
        if (page >= kStoragePages) return false;
        memset(base() + page * kPageBytes, 0xFF, kPageBytes);
        return true;
    }
    bool program_halfword(uint32_t addr, uint16_t value) override {
        if (addr % 2 != 0 || addr + 2 > kStoragePages * kPageBytes) return false;
        volatile uint16_t* cell = reinterpret_cast<volatile uint16_t*>(base() + addr);
        if (*cell != 0xFFFF && value != 0) return false;  // the F103 programs erased cells only
        *cell = value;
        return *cell == value;
    }
    void read(uint32_t addr, void* buf, uint32_t n_bytes) const override {
        if (addr + n_bytes > kStoragePages * kPageBytes) {
            memset(buf, 0xFF, n_bytes);
            return;
        }
        memcpy(buf, base() + addr, n_bytes);
    }

private:
    static uint8_t* base() { return reinterpret_cast<uint8_t*>(kStorageBase); }
};
SramFlash g_storage;

}  // namespace

ResetCause init() {
    // cycles(): TIM2 free-running at one count per instruction
    tim2().PSC = 0;
    tim2().ARR = 0xFFFFFFFFu;
    tim2().EGR = TIM_EGR_UG;
    tim2().CR1 = TIM_CR1_CEN;
    // now_us(): TIM5 at 1 MHz, 32 bits
    tim5().PSC = kTimerClockHz / 1000000u - 1u;
    tim5().ARR = 0xFFFFFFFFu;
    tim5().EGR = TIM_EGR_UG;
    tim5().CR1 = TIM_CR1_CEN;
    // control tick: TIM3 at 20 kHz, 2000 counts = 100 ms
    tim3().PSC = kTimerClockHz / 20000u - 1u;
    tim3().ARR = 2000u - 1u;
    tim3().EGR = TIM_EGR_UG;
    tim3().SR = 0;
    tim3().DIER = TIM_DIER_UIE;
    tim3().CR1 = TIM_CR1_CEN;
    enable_irq(kIrqTim3);
    // the plant link: polled (it only ever answers the firmware)
    usart3().CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE;
    return ResetCause::kPowerOn;
}

uint32_t now_us() { return tim5().CNT; }
uint32_t cycles() { return tim2().CNT; }

bool take_tick() {
    __asm volatile("cpsid i" ::: "memory");
    const bool t = g_tick;
    g_tick = false;
    __asm volatile("cpsie i" ::: "memory");
    return t;
}
uint32_t missed_ticks() { return g_missed; }
void idle() { __asm volatile("wfi"); }

namespace {
// Tick interrupt, tick k begins: the motor driver's output over tick k-1 (the command of tick k-1,
// or nothing if the dead-man cut it) and tick k-1's report go to the plant, which steps one period
// under that output and answers with the sensors as they are now.
void send_exchange() {
    pil::TickMsg m;
    m.tick = g_report.tick;
    g_exchange = g_exchange + 1;
    m.motor_duty = g_cmd.motor_duty;
    m.release = g_cmd.release ? 1 : 0;
    m.dose_state = g_report.dose_state;
    m.pipeline = g_report.pipeline;
    m.controller = g_report.controller;
    m.tick_cycles = g_report.tick_cycles;
    m.stack_used_bytes = g_report.stack_used_bytes;
    m.missed_ticks = g_missed;
    m.mass_g = g_report.mass_g;
    m.dose_id = g_report.dose_id;
    m.exchange = g_exchange;
    uint8_t frame[pil::kMaxPayload + 5];
    link_send(frame, pil::encode_tick(m, frame));
}
}  // namespace

SensorSample read_sensors() {
    // The plant answers within microseconds of host time; 50 ms of virtual time is generous and
    // still leaves the tick its period. No answer: the sensors produced nothing new.
    const uint32_t t0 = now_us();
    UsartRegs& u = usart3();
    while (now_us() - t0 < 50000u) {
        if ((u.SR & USART_SR_RXNE) == 0) continue;
        if (!g_reader.push(static_cast<uint8_t>(u.DR))) continue;
        if (g_reader.type() == pil::MsgType::kHang) {
            for (;;) __asm volatile("" ::: "memory");  // see the file comment: the loop is gone, interrupts are not
        }
        if (g_reader.type() != pil::MsgType::kSample) continue;
        SensorSample s;
        uint32_t answered = 0;
        // an answer to an earlier exchange came after its timeout: not this tick's sensors
        if (pil::decode_sample(g_reader.payload(), g_reader.length(), &answered, &s) && answered == g_exchange) {
            g_last = s;
            return s;
        }
    }
    SensorSample stale = g_last;
    stale.load_new = false;
    stale.imu_new = false;
    return stale;
}

void drive(const ActuatorCommand& cmd) {
    __asm volatile("cpsid i" ::: "memory");  // the tick interrupt sends whole commands, never half of one
    g_lease.renew();
    g_cmd = cmd;
    __asm volatile("cpsie i" ::: "memory");
}
void safe_outputs() {
    __asm volatile("cpsid i" ::: "memory");
    g_cmd = ActuatorCommand{};
    __asm volatile("cpsie i" ::: "memory");
}

void bus_open(uint32_t baud) {
    UsartRegs& u = usart2();
    u.BRR = 36000000u / baud;  // as on the chip (PCLK1 36 MHz); QEMU ignores the rate
    u.CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    enable_irq(kIrqUsart2);
}

bool bus_receive(uint8_t* byte, uint32_t* at_us) {
    const uint32_t tail = g_rx_tail;
    if (tail == g_rx_head) return false;
    *byte = g_rx_byte[tail % kRing];
    const uint32_t now = now_us();
    *at_us = now - static_cast<uint16_t>(static_cast<uint16_t>(now) - g_rx_at_us[tail % kRing]);
    __asm volatile("" ::: "memory");  // the slot is read before it is handed back to the ISR
    g_rx_tail = tail + 1;
    return true;
}

bool bus_send(const uint8_t* data, uint16_t n) {
    // DE would go high here (no GPIO in QEMU); the model sends each byte as DR is written.
    UsartRegs& u = usart2();
    for (uint16_t i = 0; i < n; ++i) {
        while ((u.SR & USART_SR_TXE) == 0) {}
        u.DR = data[i];
    }
    g_sent = true;
    return true;
}

bool bus_sent() {
    const bool s = g_sent;
    g_sent = false;
    return s;
}

void watchdog_start() {}  // QEMU has no IWDG for this machine
void watchdog_kick() {}

board::FlashDevice& storage() { return g_storage; }
uint32_t unique_id() { return 0x51100001u; }

void report(const TickReport& r) {
    __asm volatile("cpsid i" ::: "memory");  // the tick interrupt sends it: whole, never half updated
    g_report = r;
    __asm volatile("cpsie i" ::: "memory");
}

void booted(bool configured, uint8_t mount_status) {
    pil::BootMsg b;
    b.reset_cause = static_cast<uint8_t>(ResetCause::kPowerOn);
    b.configured = configured ? 1 : 0;
    b.mount_status = mount_status;
    // RAM from the stack's bottom (its start) to the end of .bss: stack + .data + .bss
    b.static_ram_bytes =
        static_cast<uint32_t>(reinterpret_cast<uintptr_t>(&_ebss) - reinterpret_cast<uintptr_t>(&_sstack));
    b.stack_bytes =
        static_cast<uint32_t>(reinterpret_cast<uintptr_t>(&_estack) - reinterpret_cast<uintptr_t>(&_sstack));
    uint8_t frame[pil::kMaxPayload + 5];
    link_send(frame, pil::encode_boot(b, frame));
    // From here the tick interrupt owns the link's sending side. A tick that came during the boot
    // asked the plant nothing: dropped, so that the loop's first tick has an exchange to read.
    __asm volatile("cpsid i" ::: "memory");
    g_tick = false;
    g_link_up = true;
    __asm volatile("cpsie i" ::: "memory");
}

uint32_t stack_used_bytes() {
    const uint32_t* w = &_sstack;
    while (w < &_estack && *w == kStackFill) ++w;
    return static_cast<uint32_t>(reinterpret_cast<uintptr_t>(&_estack) - reinterpret_cast<uintptr_t>(w));
}

}  // namespace feeder::hal

extern "C" void TIM3_IRQHandler() noexcept {
    using namespace feeder::hal;
    tim3().SR = 0;
    if (g_tick) ++g_missed;
    g_tick = true;
    // the dead-man, as in hal_stm32f103.cpp's TIM2 interrupt: two periods without a drive()
    if (g_lease.spend()) g_cmd.motor_duty = 0.0f;
    if (g_link_up) send_exchange();
}

extern "C" void USART2_IRQHandler() noexcept {
    using namespace feeder::hal;
    UsartRegs& u = usart2();
    while ((u.SR & USART_SR_RXNE) != 0) {
        const uint8_t b = static_cast<uint8_t>(u.DR);
        const uint32_t head = g_rx_head;
        if (head - g_rx_tail < kRing) {
            g_rx_byte[head % kRing] = b;
            g_rx_at_us[head % kRing] = static_cast<uint16_t>(now_us());
            __asm volatile("" ::: "memory");  // the slot is written before the head moves
            g_rx_head = head + 1;
        }
    }
}
