// The bootloader image on the STM32F103C8: start a valid application, else answer Modbus in update mode.
#include <stdint.h>
#include <string.h>

#include "chip/regs.hpp"
#include "feeder/boot/boot_registers.hpp"
#include "feeder/boot/mailbox.hpp"
#include "feeder/boot/update.hpp"
#include "feeder/modbus_rtu.hpp"

using namespace feeder::chip;
namespace boot = feeder::boot;

extern "C" volatile boot::BootMailbox _boot_mailbox;

namespace feeder::hal {
// Default_Handler (startup) calls it before its reset: the bootloader drives nothing but DE.
void safe_outputs() { GPIOA->BRR = 1u << 1; }
}  // namespace feeder::hal

namespace {

// Pins as on the board (hal_stm32f103.cpp): PA1 DE, PA2 TX, PA3 RX; PA6 motor gate and PA8
// servo driven low so that nothing moves while the unit waits for its image.
constexpr uint32_t kPinDe = 1, kPinTx = 2, kPinRx = 3, kPinMotor = 6, kPinServo = 8;
constexpr uint32_t kHsiHz = 8000000;  // the bootloader stays on HSI: no crystal or PLL to fail
constexpr uint32_t kBaud = 115200;
constexpr uint32_t kFlashBase = boot::kFlashBase;

void pin_mode(uint32_t pin, uint32_t mode_cnf) {
    volatile uint32_t& cr = pin < 8 ? GPIOA->CRL : GPIOA->CRH;
    const uint32_t shift = (pin % 8) * 4;
    cr = (cr & ~(GPIO_CR_FIELD_Msk << shift)) | (mode_cnf << shift);
}

// Microseconds from the cycle counter, accumulated so that they wrap at 2^32 us as the RTU
// slave's arithmetic expects (CYCCNT / 8 alone would wrap after 537 s).
uint32_t g_last_cyc = 0, g_us = 0, g_rem_cyc = 0;
uint32_t now_us() {
    const uint32_t c = DWT->CYCCNT;
    g_rem_cyc += c - g_last_cyc;
    g_last_cyc = c;
    g_us += g_rem_cyc / (kHsiHz / 1000000);
    g_rem_cyc %= kHsiHz / 1000000;
    return g_us;
}

// The flash below the journal (pages 0..47) as the Updater sees it. Erase and program stall
// the CPU (up to 40 ms a page); they only happen while a request is being answered, when the
// master is waiting for our reply and sends nothing.
bool flash_unlock() {
    if ((FLASH->CR & FLASH_CR_LOCK) != 0) {
        FLASH->KEYR = FLASH_KEY1;
        FLASH->KEYR = FLASH_KEY2;
    }
    FLASH->SR = FLASH_SR_EOP | FLASH_SR_PGERR | FLASH_SR_WRPRTERR;
    return (FLASH->CR & FLASH_CR_LOCK) == 0;
}
bool flash_finish() {
    (void)FLASH->SR;
    for (uint32_t i = 0; i < 4000000u && (FLASH->SR & FLASH_SR_BSY) != 0; ++i) {}
    const uint32_t sr = FLASH->SR;
    FLASH->SR = FLASH_SR_EOP | FLASH_SR_PGERR | FLASH_SR_WRPRTERR;
    FLASH->CR = FLASH_CR_LOCK;
    return (sr & (FLASH_SR_BSY | FLASH_SR_PGERR | FLASH_SR_WRPRTERR)) == 0;
}

class ChipFlash final : public boot::FlashDevice {
public:
    uint16_t page_count() const override { return boot::kDevicePages; }
    bool erase_page(uint16_t page) override {
        // the boot pages are refused here too, not only by the Updater
        if (page < boot::kStatePage || page >= boot::kDevicePages || !flash_unlock()) return false;
        const uint32_t addr = kFlashBase + page * kPageBytes;
        FLASH->CR |= FLASH_CR_PER;
        FLASH->AR = addr;
        FLASH->CR |= FLASH_CR_STRT;
        bool ok = flash_finish();
        for (uint32_t a = addr; ok && a < addr + kPageBytes; a += 4)
            ok = *reinterpret_cast<const volatile uint32_t*>(a) == ~0u;
        return ok;
    }
    bool program_halfword(uint32_t addr, uint16_t value) override {
        if ((addr & 1u) != 0 || addr < boot::kStatePage * kPageBytes || addr >= boot::kDevicePages * kPageBytes ||
            !flash_unlock()) {
            return false;
        }
        volatile uint16_t* const p = reinterpret_cast<volatile uint16_t*>(kFlashBase + addr);
        FLASH->CR |= FLASH_CR_PG;
        *p = value;
        return flash_finish() && *p == value;
    }
    void read(uint32_t addr, void* buf, uint32_t n_bytes) const override {
        if (addr > boot::kDevicePages * kPageBytes || n_bytes > boot::kDevicePages * kPageBytes - addr) {
            memset(buf, 0xFF, n_bytes);
            return;
        }
        __asm volatile("" ::: "memory");
        memcpy(buf, reinterpret_cast<const void*>(kFlashBase + addr), n_bytes);
    }
};

[[noreturn]] void system_reset() {
    __asm volatile("dsb" ::: "memory");
    SCB->AIRCR = (0x05FAu << 16) | (1u << 2);  // VECTKEY | SYSRESETREQ
    __asm volatile("dsb" ::: "memory");
    for (;;) {}
}

// Straight from reset, nothing initialised: the application finds the chip as a reset leaves it
// (only VTOR points at its table).
[[noreturn]] void jump_to_app() {
    const uint32_t vectors = kFlashBase + boot::kAppVectorsAddr;
    const uint32_t sp = *reinterpret_cast<const volatile uint32_t*>(vectors);
    const uint32_t entry = *reinterpret_cast<const volatile uint32_t*>(vectors + 4);
    SCB->VTOR = vectors;
    __asm volatile(
        "msr msp, %0\n\t"
        "bx %1" ::"r"(sp),
        "r"(entry)
        : "memory");
    for (;;) {}
}

void bus_init() {
    RCC->APB2ENR |= RCC_APB2ENR_IOPAEN;
    RCC->APB1ENR |= RCC_APB1ENR_USART2EN;
    GPIOA->BRR = (1u << kPinDe) | (1u << kPinMotor) | (1u << kPinServo);
    pin_mode(kPinDe, GPIO_MODE_OUT_2MHZ | GPIO_CNF_OUT_PP);
    pin_mode(kPinMotor, GPIO_MODE_OUT_2MHZ | GPIO_CNF_OUT_PP);
    pin_mode(kPinServo, GPIO_MODE_OUT_2MHZ | GPIO_CNF_OUT_PP);
    pin_mode(kPinTx, GPIO_MODE_OUT_50MHZ | GPIO_CNF_AF_PP);
    GPIOA->BSRR = 1u << kPinRx;  // pull-up
    pin_mode(kPinRx, GPIO_MODE_INPUT | GPIO_CNF_IN_PULL);
    USART2->BRR = (kHsiHz + kBaud / 2) / kBaud;                // PCLK1 = HSI: 69, 0.6 % off 115200
    USART2->CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE;  // polled: the loop does nothing else
    CoreDebug->DEMCR |= CoreDebug_DEMCR_TRCENA;
    DWT->CYCCNT = 0;
    DWT->CTRL |= 1u;
}

// Sends a reply with DE held, then waits for TC: the last stop bit, before the line is let go.
void bus_send(const uint8_t* data, size_t n) {
    GPIOA->BSRR = 1u << kPinDe;
    for (size_t i = 0; i < n; ++i) {
        while ((USART2->SR & USART_SR_TXE) == 0) {}
        USART2->DR = data[i];
    }
    while ((USART2->SR & USART_SR_TC) == 0) {}
    GPIOA->BRR = 1u << kPinDe;
}

ChipFlash g_flash;
boot::Updater g_updater{g_flash};
feeder::RtuSlave g_slave;

}  // namespace

int main() {
    const uint8_t asked_at = boot::mailbox_take(_boot_mailbox);
    // counted: a valid application that never confirmed kMaxUnconfirmedBoots starts stays here
    const boot::BootDecision d = boot::decide_boot_counted(g_flash, asked_at != 0);
    if (d.action == boot::BootAction::kJumpToApp) jump_to_app();

    bus_init();
    g_updater.mount();
    // The address: the open transfer's (a power cut in the middle), else the application's
    // request, else the default of an unconfigured unit.
    uint8_t address = asked_at;
    if (g_updater.open() && g_updater.request().unit_address != 0) address = g_updater.request().unit_address;
    if (address == 0) address = feeder::kMbMaxUnitAddress;
    boot::BootIdentity id;
    id.unit_id = address;
    const volatile uint32_t* uid = reinterpret_cast<const volatile uint32_t*>(UID_BASE);
    id.serial = uid[0] ^ uid[1] ^ uid[2];
    id.fw_major = 1;
    static boot::BootRegisters bank(g_updater, id, d.app);
    g_slave.configure(address, kBaud, &bank);
    for (;;) {
        const uint32_t sr = USART2->SR;
        if ((sr & (USART_SR_ORE | USART_SR_FE | USART_SR_NE | USART_SR_PE)) != 0) {
            (void)USART2->DR;
            g_slave.on_rx_error(now_us());
        } else if ((sr & USART_SR_RXNE) != 0) {
            g_slave.on_byte(static_cast<uint8_t>(USART2->DR), now_us());
        }
        g_slave.poll(now_us());
        const uint8_t* tx = nullptr;
        size_t n = 0;
        if (g_slave.take_response(tx, n)) {
            bus_send(tx, n);
            g_slave.on_tx_complete();
            if (bank.reset_requested()) {
                // run_application: the gateway asks for the application again (it may have found
                // it valid but unconfirmed): its count starts over; after a commit it is empty
                (void)boot::allow_another_boot(g_flash);
                system_reset();
            }
        }
    }
}
