// STM32F103 (medium density) and Cortex-M3 core registers used by the board layer, named as in RM0008 / PM0056.
#pragma once
#include <stddef.h>
#include <stdint.h>

namespace feeder::chip {

// A peripheral at a fixed address, used as RCC->CR. constexpr and no object in RAM: every
// access compiles to a literal-pool address plus an offset, and no dynamic initialisation.
template <typename Regs, uintptr_t kBase>
struct Periph {
    Regs* operator->() const { return reinterpret_cast<Regs*>(kBase); }
    Regs& operator*() const { return *reinterpret_cast<Regs*>(kBase); }
};

// ------------------------------------------------------------------ RCC (RM0008 7.3)
struct RccRegs {
    volatile uint32_t CR, CFGR, CIR, APB2RSTR, APB1RSTR, AHBENR, APB2ENR, APB1ENR, BDCR, CSR;
};
static_assert(offsetof(RccRegs, CFGR) == 0x04 && offsetof(RccRegs, APB2ENR) == 0x18 &&
              offsetof(RccRegs, APB1ENR) == 0x1C && offsetof(RccRegs, CSR) == 0x24);
inline constexpr Periph<RccRegs, 0x40021000> RCC{};

constexpr uint32_t RCC_CR_HSION = 1u << 0;
constexpr uint32_t RCC_CR_HSEON = 1u << 16;
constexpr uint32_t RCC_CR_HSERDY = 1u << 17;
constexpr uint32_t RCC_CR_PLLON = 1u << 24;
constexpr uint32_t RCC_CR_PLLRDY = 1u << 25;

constexpr uint32_t RCC_CFGR_SW_Msk = 3u << 0;
constexpr uint32_t RCC_CFGR_SW_PLL = 2u << 0;
constexpr uint32_t RCC_CFGR_SWS_Msk = 3u << 2;
constexpr uint32_t RCC_CFGR_SWS_PLL = 2u << 2;
constexpr uint32_t RCC_CFGR_HPRE_DIV1 = 0u << 4;
constexpr uint32_t RCC_CFGR_PPRE1_DIV2 = 4u << 8;
constexpr uint32_t RCC_CFGR_PPRE2_DIV1 = 0u << 11;
constexpr uint32_t RCC_CFGR_PLLSRC_HSE = 1u << 16;  // 0: HSI / 2
constexpr uint32_t RCC_CFGR_PLLMUL_Pos = 18;
constexpr uint32_t RCC_CFGR_PLLMUL_Msk = 0xFu << RCC_CFGR_PLLMUL_Pos;
constexpr uint32_t rcc_cfgr_pllmul(uint32_t mul) { return (mul - 2u) << RCC_CFGR_PLLMUL_Pos; }  // x2..x16

constexpr uint32_t RCC_APB2ENR_IOPAEN = 1u << 2;
constexpr uint32_t RCC_APB2ENR_IOPBEN = 1u << 3;
constexpr uint32_t RCC_APB2ENR_TIM1EN = 1u << 11;
constexpr uint32_t RCC_APB1ENR_TIM2EN = 1u << 0;
constexpr uint32_t RCC_APB1ENR_TIM3EN = 1u << 1;
constexpr uint32_t RCC_APB1ENR_TIM4EN = 1u << 2;
constexpr uint32_t RCC_APB1ENR_USART2EN = 1u << 17;
constexpr uint32_t RCC_APB1ENR_I2C2EN = 1u << 22;

constexpr uint32_t RCC_CSR_RMVF = 1u << 24;
constexpr uint32_t RCC_CSR_PINRSTF = 1u << 26;
constexpr uint32_t RCC_CSR_PORRSTF = 1u << 27;
constexpr uint32_t RCC_CSR_SFTRSTF = 1u << 28;
constexpr uint32_t RCC_CSR_IWDGRSTF = 1u << 29;
constexpr uint32_t RCC_CSR_WWDGRSTF = 1u << 30;
constexpr uint32_t RCC_CSR_LPWRRSTF = 1u << 31;

// ------------------------------------------------------------------ FLASH (RM0008 3.3.3, PM0075)
struct FlashRegs {
    volatile uint32_t ACR, KEYR, OPTKEYR, SR, CR, AR, RESERVED, OBR, WRPR;
};
static_assert(offsetof(FlashRegs, SR) == 0x0C && offsetof(FlashRegs, AR) == 0x14 && offsetof(FlashRegs, WRPR) == 0x20);
inline constexpr Periph<FlashRegs, 0x40022000> FLASH{};

constexpr uint32_t FLASH_ACR_LATENCY_2 = 2u << 0;  // 48 < SYSCLK <= 72 MHz
constexpr uint32_t FLASH_ACR_PRFTBE = 1u << 4;
constexpr uint32_t FLASH_KEY1 = 0x45670123u;
constexpr uint32_t FLASH_KEY2 = 0xCDEF89ABu;
constexpr uint32_t FLASH_SR_BSY = 1u << 0;
constexpr uint32_t FLASH_SR_PGERR = 1u << 2;
constexpr uint32_t FLASH_SR_WRPRTERR = 1u << 4;
constexpr uint32_t FLASH_SR_EOP = 1u << 5;
constexpr uint32_t FLASH_CR_PG = 1u << 0;
constexpr uint32_t FLASH_CR_PER = 1u << 1;
constexpr uint32_t FLASH_CR_STRT = 1u << 6;
constexpr uint32_t FLASH_CR_LOCK = 1u << 7;

// ------------------------------------------------------------------ GPIO (RM0008 9.2)
struct GpioRegs {
    volatile uint32_t CRL, CRH, IDR, ODR, BSRR, BRR, LCKR;
};
static_assert(offsetof(GpioRegs, IDR) == 0x08 && offsetof(GpioRegs, BSRR) == 0x10 && offsetof(GpioRegs, LCKR) == 0x18);
inline constexpr Periph<GpioRegs, 0x40010800> GPIOA{};
inline constexpr Periph<GpioRegs, 0x40010C00> GPIOB{};

// One pin's 4-bit field of CRL/CRH: CNF[1:0] << 2 | MODE[1:0] (RM0008 table 20).
constexpr uint32_t GPIO_MODE_INPUT = 0u, GPIO_MODE_OUT_10MHZ = 1u, GPIO_MODE_OUT_2MHZ = 2u, GPIO_MODE_OUT_50MHZ = 3u;
constexpr uint32_t GPIO_CNF_IN_PULL = 2u << 2;  // pull-up or -down chosen by ODR
constexpr uint32_t GPIO_CNF_OUT_PP = 0u << 2, GPIO_CNF_OUT_OD = 1u << 2;
constexpr uint32_t GPIO_CNF_AF_PP = 2u << 2, GPIO_CNF_AF_OD = 3u << 2;
constexpr uint32_t GPIO_CR_FIELD_Msk = 0xFu;

// ------------------------------------------------------------------ USART (RM0008 27.6)
struct UsartRegs {
    volatile uint32_t SR, DR, BRR, CR1, CR2, CR3, GTPR;
};
static_assert(offsetof(UsartRegs, BRR) == 0x08 && offsetof(UsartRegs, CR1) == 0x0C &&
              offsetof(UsartRegs, GTPR) == 0x18);
inline constexpr Periph<UsartRegs, 0x40004400> USART2{};
inline constexpr Periph<UsartRegs, 0x40004800> USART3{};  // the PIL board's plant link

constexpr uint32_t USART_SR_PE = 1u << 0;
constexpr uint32_t USART_SR_FE = 1u << 1;
constexpr uint32_t USART_SR_NE = 1u << 2;
constexpr uint32_t USART_SR_ORE = 1u << 3;
constexpr uint32_t USART_SR_RXNE = 1u << 5;
constexpr uint32_t USART_SR_TC = 1u << 6;
constexpr uint32_t USART_SR_TXE = 1u << 7;
constexpr uint32_t USART_CR1_RE = 1u << 2;
constexpr uint32_t USART_CR1_TE = 1u << 3;
constexpr uint32_t USART_CR1_RXNEIE = 1u << 5;
constexpr uint32_t USART_CR1_TCIE = 1u << 6;
constexpr uint32_t USART_CR1_TXEIE = 1u << 7;
constexpr uint32_t USART_CR1_UE = 1u << 13;

// ------------------------------------------------------------------ TIM1 (advanced) and TIM2..4 (RM0008 14.4, 15.4)
// One layout for both: RCR and BDTR exist on TIM1 only (reserved on TIM2..4).
struct TimRegs {
    volatile uint32_t CR1, CR2, SMCR, DIER, SR, EGR, CCMR1, CCMR2, CCER, CNT, PSC, ARR, RCR, CCR1, CCR2, CCR3, CCR4,
        BDTR, DCR, DMAR;
};
static_assert(offsetof(TimRegs, CCMR1) == 0x18 && offsetof(TimRegs, CNT) == 0x24 && offsetof(TimRegs, CCR1) == 0x34 &&
              offsetof(TimRegs, BDTR) == 0x44 && offsetof(TimRegs, DMAR) == 0x4C);
inline constexpr Periph<TimRegs, 0x40012C00> TIM1{};
inline constexpr Periph<TimRegs, 0x40000000> TIM2{};
inline constexpr Periph<TimRegs, 0x40000400> TIM3{};
inline constexpr Periph<TimRegs, 0x40000800> TIM4{};

constexpr uint32_t TIM_CR1_CEN = 1u << 0;
constexpr uint32_t TIM_CR1_URS = 1u << 2;
constexpr uint32_t TIM_CR1_ARPE = 1u << 7;
constexpr uint32_t TIM_SMCR_SMS_ENCODER3 = 3u << 0;  // count on TI1 and TI2 edges
constexpr uint32_t TIM_DIER_UIE = 1u << 0;
constexpr uint32_t TIM_SR_UIF = 1u << 0;
constexpr uint32_t TIM_EGR_UG = 1u << 0;
constexpr uint32_t TIM_CCMR1_OC1PE = 1u << 3;
constexpr uint32_t TIM_CCMR1_OC1M_PWM1 = 6u << 4;
constexpr uint32_t TIM_CCMR1_OC1M_FORCE_LOW = 4u << 4;  // OC1REF held inactive at once, whatever CCR1 says
constexpr uint32_t TIM_CCMR1_CC1S_TI1 = 1u << 0;
constexpr uint32_t TIM_CCMR1_IC1F_Pos = 4;
constexpr uint32_t TIM_CCMR1_CC2S_TI2 = 1u << 8;
constexpr uint32_t TIM_CCMR1_IC2F_Pos = 12;
constexpr uint32_t TIM_CCER_CC1E = 1u << 0;
constexpr uint32_t TIM_BDTR_MOE = 1u << 15;

// ------------------------------------------------------------------ I2C (RM0008 26.6)
struct I2cRegs {
    volatile uint32_t CR1, CR2, OAR1, OAR2, DR, SR1, SR2, CCR, TRISE;
};
static_assert(offsetof(I2cRegs, DR) == 0x10 && offsetof(I2cRegs, SR2) == 0x18 && offsetof(I2cRegs, TRISE) == 0x20);
inline constexpr Periph<I2cRegs, 0x40005800> I2C2{};

constexpr uint32_t I2C_CR1_PE = 1u << 0;
constexpr uint32_t I2C_CR1_START = 1u << 8;
constexpr uint32_t I2C_CR1_STOP = 1u << 9;
constexpr uint32_t I2C_CR1_ACK = 1u << 10;
constexpr uint32_t I2C_CR1_POS = 1u << 11;
constexpr uint32_t I2C_CR1_SWRST = 1u << 15;
constexpr uint32_t I2C_CR2_FREQ_Msk = 0x3Fu;
constexpr uint32_t I2C_CCR_FS = 1u << 15;  // fast mode, DUTY = 0: t_low = 2 t_high
constexpr uint32_t I2C_SR1_SB = 1u << 0;
constexpr uint32_t I2C_SR1_ADDR = 1u << 1;
constexpr uint32_t I2C_SR1_BTF = 1u << 2;
constexpr uint32_t I2C_SR1_RXNE = 1u << 6;
constexpr uint32_t I2C_SR1_TXE = 1u << 7;
constexpr uint32_t I2C_SR1_BERR = 1u << 8;
constexpr uint32_t I2C_SR1_ARLO = 1u << 9;
constexpr uint32_t I2C_SR1_AF = 1u << 10;
constexpr uint32_t I2C_SR2_MSL = 1u << 0;
constexpr uint32_t I2C_SR2_BUSY = 1u << 1;

// ------------------------------------------------------------------ IWDG (RM0008 19.4)
struct IwdgRegs {
    volatile uint32_t KR, PR, RLR, SR;
};
static_assert(offsetof(IwdgRegs, SR) == 0x0C);
inline constexpr Periph<IwdgRegs, 0x40003000> IWDG{};

constexpr uint32_t IWDG_KR_UNLOCK = 0x5555u;  // write access to PR and RLR
constexpr uint32_t IWDG_KR_RELOAD = 0xAAAAu;
constexpr uint32_t IWDG_KR_START = 0xCCCCu;
constexpr uint32_t IWDG_PR_DIV32 = 3u;
constexpr uint32_t IWDG_SR_PVU = 1u << 0;
constexpr uint32_t IWDG_SR_RVU = 1u << 1;

// ------------------------------------------------------------------ device electronic signature (RM0008 30.2)
constexpr uintptr_t UID_BASE = 0x1FFFF7E8u;  // 96 bits, three words

// ------------------------------------------------------------------ Cortex-M3 core (PM0056 4.x)
struct SysTickRegs {
    volatile uint32_t CTRL, LOAD, VAL, CALIB;
};
inline constexpr Periph<SysTickRegs, 0xE000E010> SysTick{};
constexpr uint32_t SysTick_CTRL_ENABLE = 1u << 0;
constexpr uint32_t SysTick_CTRL_TICKINT = 1u << 1;
constexpr uint32_t SysTick_CTRL_CLKSOURCE = 1u << 2;  // processor clock, not HCLK / 8

struct NvicRegs {
    volatile uint32_t ISER[8];
    uint32_t RESERVED0[24];
    volatile uint32_t ICER[8];
    uint32_t RESERVED1[24];
    volatile uint32_t ISPR[8];
    uint32_t RESERVED2[24];
    volatile uint32_t ICPR[8];
    uint32_t RESERVED3[24];
    volatile uint32_t IABR[8];
    uint32_t RESERVED4[56];
    volatile uint8_t IP[240];
};
static_assert(offsetof(NvicRegs, ICER) == 0x80 && offsetof(NvicRegs, IABR) == 0x200 && offsetof(NvicRegs, IP) == 0x300);
inline constexpr Periph<NvicRegs, 0xE000E100> NVIC{};
constexpr uint32_t NVIC_PRIO_BITS = 4;  // STM32F1: the upper 4 bits of each priority byte

struct ScbRegs {
    volatile uint32_t CPUID, ICSR, VTOR, AIRCR, SCR, CCR, SHPR1, SHPR2, SHPR3, SHCSR;
};
static_assert(offsetof(ScbRegs, ICSR) == 0x04 && offsetof(ScbRegs, SHPR3) == 0x20);
inline constexpr Periph<ScbRegs, 0xE000ED00> SCB{};
constexpr uint32_t SCB_ICSR_PENDSTSET = 1u << 26;
constexpr uint32_t SCB_SHPR3_PRI_15_Pos = 24;  // SysTick

struct CoreDebugRegs {
    volatile uint32_t DHCSR, DCRSR, DCRDR, DEMCR;
};
inline constexpr Periph<CoreDebugRegs, 0xE000EDF0> CoreDebug{};
constexpr uint32_t CoreDebug_DEMCR_TRCENA = 1u << 24;

struct DwtRegs {
    volatile uint32_t CTRL, CYCCNT;
};
inline constexpr Periph<DwtRegs, 0xE0001000> DWT{};
constexpr uint32_t DWT_CTRL_CYCCNTENA = 1u << 0;

// STM32F103 medium density IRQ numbers (RM0008 table 63).
constexpr uint32_t TIM2_IRQn = 28;
constexpr uint32_t USART2_IRQn = 38;

inline void nvic_enable(uint32_t irq, uint32_t priority) {
    NVIC->IP[irq] = static_cast<uint8_t>(priority << (8u - NVIC_PRIO_BITS));
    NVIC->ISER[irq >> 5] = 1u << (irq & 31u);
}

// PRIMASK save/restore, so a critical section nests inside one that is already masked.
inline uint32_t irq_save() {
    uint32_t primask;
    __asm volatile("mrs %0, primask\n\tcpsid i" : "=r"(primask)::"memory");
    return primask;
}
inline void irq_restore(uint32_t primask) { __asm volatile("msr primask, %0" ::"r"(primask) : "memory"); }

}  // namespace feeder::chip
