// Reset path, vector table and heap/exception stubs for the STM32F103C8 (medium density).
#include <errno.h>
#include <stddef.h>
#include <stdint.h>

#include "feeder/boot/mailbox.hpp"

// Linker-script symbols (stm32f103c8.ld); only their addresses mean anything.
extern "C" {
extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _sstack, _estack;
using InitFn = void (*)();
extern InitFn __init_array_start[], __init_array_end[];

int main();
void Reset_Handler();
void Default_Handler() noexcept;
}

// ------------------------------------------------------------------ fault / unused IRQs
namespace {
[[noreturn]] void halt() {
    for (;;) {}
}
}  // namespace

namespace feeder::hal {
void safe_outputs();
}

namespace {
[[noreturn]] void system_reset() {
    constexpr uint32_t kAircrVectKey = 0x05FAu << 16, kAircrSysResetReq = 1u << 2;
    __asm volatile("dsb" ::: "memory");
    *reinterpret_cast<volatile uint32_t*>(0xE000ED0Cu) = kAircrVectKey | kAircrSysResetReq;  // SCB->AIRCR
    __asm volatile("dsb" ::: "memory");
    halt();
}
}  // namespace

// Only `used` and noexcept: each weak alias below must declare what its target declares.
extern "C" __attribute__((used)) void Default_Handler() noexcept {
    // A fault or a stray interrupt: belt off and tray closed, then a system reset (also before
    // the watchdog runs); after it the journal closes the dose that was running.
    feeder::hal::safe_outputs();
    system_reset();
}

// The top 16 B of SRAM, outside every image (the linker scripts' _boot_mailbox).
extern "C" volatile feeder::boot::BootMailbox _boot_mailbox;

// The application's hand-over to the bootloader (hal.hpp): the request survives the reset in
// SRAM. An image without a bootloader below it simply boots again (nothing reads the mailbox).
namespace feeder::hal {
void enter_bootloader(uint8_t unit_address) {
    feeder::boot::mailbox_request(_boot_mailbox, unit_address);
    system_reset();
}
}  // namespace feeder::hal

// Weak so the board layer overrides any of them just by defining a function of the same name.
#define FEEDER_WEAK_HANDLER(name) extern "C" void name() noexcept __attribute__((weak, alias("Default_Handler")))

FEEDER_WEAK_HANDLER(NMI_Handler);
FEEDER_WEAK_HANDLER(HardFault_Handler);
FEEDER_WEAK_HANDLER(MemManage_Handler);
FEEDER_WEAK_HANDLER(BusFault_Handler);
FEEDER_WEAK_HANDLER(UsageFault_Handler);
FEEDER_WEAK_HANDLER(SVC_Handler);
FEEDER_WEAK_HANDLER(DebugMon_Handler);
FEEDER_WEAK_HANDLER(PendSV_Handler);
FEEDER_WEAK_HANDLER(SysTick_Handler);

FEEDER_WEAK_HANDLER(WWDG_IRQHandler);
FEEDER_WEAK_HANDLER(PVD_IRQHandler);
FEEDER_WEAK_HANDLER(TAMPER_IRQHandler);
FEEDER_WEAK_HANDLER(RTC_IRQHandler);
FEEDER_WEAK_HANDLER(FLASH_IRQHandler);
FEEDER_WEAK_HANDLER(RCC_IRQHandler);
FEEDER_WEAK_HANDLER(EXTI0_IRQHandler);
FEEDER_WEAK_HANDLER(EXTI1_IRQHandler);
FEEDER_WEAK_HANDLER(EXTI2_IRQHandler);
FEEDER_WEAK_HANDLER(EXTI3_IRQHandler);
FEEDER_WEAK_HANDLER(EXTI4_IRQHandler);
FEEDER_WEAK_HANDLER(DMA1_Channel1_IRQHandler);
FEEDER_WEAK_HANDLER(DMA1_Channel2_IRQHandler);
FEEDER_WEAK_HANDLER(DMA1_Channel3_IRQHandler);
FEEDER_WEAK_HANDLER(DMA1_Channel4_IRQHandler);
FEEDER_WEAK_HANDLER(DMA1_Channel5_IRQHandler);
FEEDER_WEAK_HANDLER(DMA1_Channel6_IRQHandler);
FEEDER_WEAK_HANDLER(DMA1_Channel7_IRQHandler);
FEEDER_WEAK_HANDLER(ADC1_2_IRQHandler);
FEEDER_WEAK_HANDLER(USB_HP_CAN1_TX_IRQHandler);
FEEDER_WEAK_HANDLER(USB_LP_CAN1_RX0_IRQHandler);
FEEDER_WEAK_HANDLER(CAN1_RX1_IRQHandler);
FEEDER_WEAK_HANDLER(CAN1_SCE_IRQHandler);
FEEDER_WEAK_HANDLER(EXTI9_5_IRQHandler);
FEEDER_WEAK_HANDLER(TIM1_BRK_IRQHandler);
FEEDER_WEAK_HANDLER(TIM1_UP_IRQHandler);
FEEDER_WEAK_HANDLER(TIM1_TRG_COM_IRQHandler);
FEEDER_WEAK_HANDLER(TIM1_CC_IRQHandler);
FEEDER_WEAK_HANDLER(TIM2_IRQHandler);
FEEDER_WEAK_HANDLER(TIM3_IRQHandler);
FEEDER_WEAK_HANDLER(TIM4_IRQHandler);
FEEDER_WEAK_HANDLER(I2C1_EV_IRQHandler);
FEEDER_WEAK_HANDLER(I2C1_ER_IRQHandler);
FEEDER_WEAK_HANDLER(I2C2_EV_IRQHandler);
FEEDER_WEAK_HANDLER(I2C2_ER_IRQHandler);
FEEDER_WEAK_HANDLER(SPI1_IRQHandler);
FEEDER_WEAK_HANDLER(SPI2_IRQHandler);
FEEDER_WEAK_HANDLER(USART1_IRQHandler);
FEEDER_WEAK_HANDLER(USART2_IRQHandler);
FEEDER_WEAK_HANDLER(USART3_IRQHandler);
FEEDER_WEAK_HANDLER(EXTI15_10_IRQHandler);
FEEDER_WEAK_HANDLER(RTC_Alarm_IRQHandler);
FEEDER_WEAK_HANDLER(USBWakeUp_IRQHandler);

#undef FEEDER_WEAK_HANDLER

// ------------------------------------------------------------------ vector table
namespace {

using Handler = void (*)();
constexpr int kSystemVectors = 15;  // after the initial SP: Reset .. SysTick
constexpr int kIrqVectors = 43;     // STM32F103 medium density: WWDG (0) .. USBWakeUp (42)

struct VectorTable {
    const void* initial_sp;
    Handler system[kSystemVectors];
    Handler irq[kIrqVectors];
};

// constexpr: a table that needed dynamic initialisation would sit in RAM, zero, at reset.
__attribute__((section(".isr_vector"), used)) constexpr VectorTable kVectorTable = {
    &_estack,
    {
        Reset_Handler,
        NMI_Handler,
        HardFault_Handler,
        MemManage_Handler,
        BusFault_Handler,
        UsageFault_Handler,
        nullptr,
        nullptr,
        nullptr,
        nullptr,  // reserved
        SVC_Handler,
        DebugMon_Handler,
        nullptr,  // reserved
        PendSV_Handler,
        SysTick_Handler,
    },
    {
        WWDG_IRQHandler,
        PVD_IRQHandler,
        TAMPER_IRQHandler,
        RTC_IRQHandler,
        FLASH_IRQHandler,
        RCC_IRQHandler,
        EXTI0_IRQHandler,
        EXTI1_IRQHandler,
        EXTI2_IRQHandler,
        EXTI3_IRQHandler,
        EXTI4_IRQHandler,
        DMA1_Channel1_IRQHandler,
        DMA1_Channel2_IRQHandler,
        DMA1_Channel3_IRQHandler,
        DMA1_Channel4_IRQHandler,
        DMA1_Channel5_IRQHandler,
        DMA1_Channel6_IRQHandler,
        DMA1_Channel7_IRQHandler,
        ADC1_2_IRQHandler,
        USB_HP_CAN1_TX_IRQHandler,
        USB_LP_CAN1_RX0_IRQHandler,
        CAN1_RX1_IRQHandler,
        CAN1_SCE_IRQHandler,
        EXTI9_5_IRQHandler,
        TIM1_BRK_IRQHandler,
        TIM1_UP_IRQHandler,
        TIM1_TRG_COM_IRQHandler,
        TIM1_CC_IRQHandler,
        TIM2_IRQHandler,
        TIM3_IRQHandler,
        TIM4_IRQHandler,
        I2C1_EV_IRQHandler,
        I2C1_ER_IRQHandler,
        I2C2_EV_IRQHandler,
        I2C2_ER_IRQHandler,
        SPI1_IRQHandler,
        SPI2_IRQHandler,
        USART1_IRQHandler,
        USART2_IRQHandler,
        USART3_IRQHandler,
        EXTI15_10_IRQHandler,
        RTC_Alarm_IRQHandler,
        USBWakeUp_IRQHandler,
    },
};

static_assert(sizeof(VectorTable) == (1 + kSystemVectors + kIrqVectors) * 4,
              "vector table must be exactly one word per slot");

}  // namespace

// ------------------------------------------------------------------ reset
// Also read by the board layers' stack_used_bytes().
extern "C" const uint32_t kStackFill = 0xA5A5A5A5u;
extern "C" __attribute__((noreturn, used)) void Reset_Handler() {
    // Stack fill pattern for the high-water mark (hal::stack_used_bytes): every word below this
    // frame, down to the end of the reservation. 64 B of margin for this function's own frame.
    {
        uint32_t* sp = nullptr;
        __asm volatile("mov %0, sp" : "=r"(sp));
        for (uint32_t* w = &_sstack; w < sp - 16;) *w++ = kStackFill;
    }
    // Plain loops: GCC may turn them into memcpy/memset, which is fine, as newlib's versions
    // touch no static data. Nothing before this point may rely on .data or .bss.
    const uint32_t* src = &_sidata;
    for (uint32_t* dst = &_sdata; dst < &_edata;) *dst++ = *src++;
    for (uint32_t* dst = &_sbss; dst < &_ebss;) *dst++ = 0u;

    // -nostartfiles leaves no __libc_init_array (which would also call a crti _init we don't
    // link), so static constructors run here.
    for (InitFn* fn = __init_array_start; fn < __init_array_end; ++fn) (*fn)();

    main();
    // main() is an endless loop; a return is a bug, treat it like any other fault.
    halt();
}

// ------------------------------------------------------------------ heap / C++ runtime stubs
// There is no heap: any malloc that slips in gets nothing instead of growing over the stack.
// (It would also be caught by tests/arm/check_elf.sh, as malloc itself must not be linked.)
extern "C" void* _sbrk(ptrdiff_t /*increment*/) {
    errno = ENOMEM;
    return reinterpret_cast<void*>(-1);
}

// newlib's own __errno goes through _impure_ptr and drags in the 96-byte reentrancy struct
// (impure_data) just so libm's expf/sqrtf wrappers can report ERANGE/EDOM. Single-threaded,
// nobody reads errno: a plain int serves them and keeps the struct out.
extern "C" int* __errno() {
    static int errno_value;
    return &errno_value;
}

// A pure virtual call is a bug; libstdc++'s version would print through stdio and abort.
extern "C" void __cxa_pure_virtual() { halt(); }

// Virtual destructors make GCC emit "deleting destructors" that reference operator delete even
// though nothing is ever deleted. Defining them here keeps libstdc++'s (and free()) out.
// No operator new is defined on purpose: a `new` pulls libstdc++'s, hence malloc, and fails
// check_elf.sh.
void operator delete(void* /*p*/) noexcept { halt(); }
void operator delete(void* /*p*/, size_t /*size*/) noexcept { halt(); }
