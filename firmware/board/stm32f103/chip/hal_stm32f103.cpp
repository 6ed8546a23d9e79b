// feeder::hal on the STM32F103C8 (Blue Pill): clocks, tick, RS-485 UART, HX711, BNO055, PWM, encoder, IWDG, flash pages.
//
// Pin map (default alternate-function mapping, no AFIO remap)
//   pin   function            peripheral   configuration
//   PA1   RS-485 DE           GPIO         push-pull out 2 MHz, low = receive
//   PA2   RS-485 DI (TX)      USART2_TX    AF push-pull 50 MHz
//   PA3   RS-485 RO (RX)      USART2_RX    input, pull-up
//   PA6   belt motor PWM      TIM3_CH1     AF push-pull 2 MHz, 20 kHz
//   PA8   tray servo          TIM1_CH1     AF push-pull 2 MHz, 50 Hz, 1000 us closed / 2000 us release
//   PB6   belt encoder A      TIM4_CH1     input, pull-up (encoder mode 3)
//   PB7   belt encoder B      TIM4_CH2     input, pull-up
//   PB10  BNO055 SCL          I2C2_SCL     AF open-drain 10 MHz (external pull-ups), 400 kHz
//   PB11  BNO055 SDA          I2C2_SDA     AF open-drain 10 MHz
//   PB12  HX711 SCK           GPIO         push-pull out 2 MHz (also TIM1_BKIN: BKE stays 0)
//   PB13  HX711 DOUT          GPIO         input, pull-up (also TIM1_CH1N: CC1NE stays 0)
// Clock: HSE 8 MHz x9 = 72 MHz (fallback HSI/2 x16 = 64 MHz), AHB /1, APB1 /2, APB2 /1, so every
// timer clock (APB1 x2, APB2 x1) equals SYSCLK. Interrupt priorities: USART2 1, SysTick 2, TIM2 3.
// Motor dead-man: TIM2's interrupt (the tick) forces TIM3_CH1 low when two periods pass without a
// drive() (board::MotorLease), so a hung main loop loses the belt within two control ticks.
#include <string.h>

#include "feeder/board/bno055.hpp"
#include "feeder/board/hal.hpp"
#include "feeder/board/hx711.hpp"
#include "feeder/board/motor_lease.hpp"
#include "feeder/boot/boot_count.hpp"
#include "regs.hpp"

extern "C" {
extern uint32_t _sstack, _estack;      // the stack region
extern const uint32_t kStackFill;      // what Reset_Handler filled it with (startup_stm32f103.cpp)
extern const uint8_t _app_after_boot;  // its address is 1 when a bootloader started this image (the .ld)
}

namespace feeder::hal {
namespace {

using namespace feeder::chip;

// ------------------------------------------------------------------ clocks and busy-waits
constexpr uint32_t kHseHz = 8000000;  // the Blue Pill's crystal
constexpr uint32_t kHsiHz = 8000000;
constexpr uint32_t kPllMulHse = 9;   // 8 MHz x9 = 72 MHz
constexpr uint32_t kPllMulHsi = 16;  // HSI/2 x16 = 64 MHz
constexpr uint32_t kHzPerMhz = 1000000;
constexpr uint32_t kHseStartupUs = 50000;  // crystals start in ~2 ms; ST's HAL allows 100 ms
constexpr uint32_t kPllLockUs = 2000;      // t_LOCK 200 us max
constexpr uint32_t kClockSwitchUs = 1000;

uint32_t g_sysclk_hz = kHsiHz;  // the real clock, whichever source came up; every divider derives from it
uint32_t g_cycles_per_us = kHsiHz / kHzPerMhz;
bool g_hse_ok = false;  // false: running from HSI (nothing reports it; see the debugger)

uint32_t pclk1_hz() { return g_sysclk_hz / 2; }

// A bounded wait, polled once per loop pass. The pass count also ends it should the cycle
// counter not run (a pass takes several cycles, so that bound is never the shorter one).
class Deadline {
public:
    explicit Deadline(uint32_t us) : start_(DWT->CYCCNT), budget_(us * g_cycles_per_us), passes_(budget_) {}
    bool expired() { return passes_-- == 0 || DWT->CYCCNT - start_ >= budget_; }

private:
    uint32_t start_, budget_, passes_;
};

bool wait_reg(const volatile uint32_t& reg, uint32_t mask, uint32_t value, uint32_t timeout_us) {
    Deadline d(timeout_us);
    while ((reg & mask) != value) {
        if (d.expired()) return false;
    }
    return true;
}

void spin_us(uint32_t us) {
    Deadline d(us);
    while (!d.expired()) {}
}

void clock_init() {
    RCC->CR |= RCC_CR_HSEON;
    g_hse_ok = wait_reg(RCC->CR, RCC_CR_HSERDY, RCC_CR_HSERDY, kHseStartupUs);
    if (!g_hse_ok) RCC->CR &= ~RCC_CR_HSEON;
    // Wait states before the clock rises. HSI stays on: flash erase/program needs it (RM0008 3.3.3).
    FLASH->ACR = FLASH_ACR_PRFTBE | FLASH_ACR_LATENCY_2;
    RCC->CFGR = RCC_CFGR_HPRE_DIV1 | RCC_CFGR_PPRE1_DIV2 | RCC_CFGR_PPRE2_DIV1 |
                (g_hse_ok ? RCC_CFGR_PLLSRC_HSE | rcc_cfgr_pllmul(kPllMulHse) : rcc_cfgr_pllmul(kPllMulHsi));
    RCC->CR |= RCC_CR_PLLON;
    if (wait_reg(RCC->CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY, kPllLockUs)) {
        RCC->CFGR = (RCC->CFGR & ~RCC_CFGR_SW_Msk) | RCC_CFGR_SW_PLL;
        (void)wait_reg(RCC->CFGR, RCC_CFGR_SWS_Msk, RCC_CFGR_SWS_PLL, kClockSwitchUs);
    }
    // Whatever SWS says is the truth (a PLL that never locked leaves us on HSI at 8 MHz).
    if ((RCC->CFGR & RCC_CFGR_SWS_Msk) == RCC_CFGR_SWS_PLL) {
        g_sysclk_hz = g_hse_ok ? kHseHz * kPllMulHse : kHsiHz / 2 * kPllMulHsi;
    } else {
        RCC->CR &= ~RCC_CR_PLLON;
        g_sysclk_hz = kHsiHz;
    }
    g_cycles_per_us = g_sysclk_hz / kHzPerMhz;
}

// ------------------------------------------------------------------ pins
constexpr uint32_t kPinDe = 1, kPinTx = 2, kPinRx = 3, kPinMotor = 6, kPinServo = 8;                     // port A
constexpr uint32_t kPinEncA = 6, kPinEncB = 7, kPinScl = 10, kPinSda = 11, kPinSck = 12, kPinDout = 13;  // port B
constexpr uint32_t bit(uint32_t pin) { return 1u << pin; }

constexpr uint32_t kInPull = GPIO_CNF_IN_PULL | GPIO_MODE_INPUT;
constexpr uint32_t kOutPp = GPIO_CNF_OUT_PP | GPIO_MODE_OUT_2MHZ;
constexpr uint32_t kOutOd = GPIO_CNF_OUT_OD | GPIO_MODE_OUT_10MHZ;
constexpr uint32_t kAfPpSlow = GPIO_CNF_AF_PP | GPIO_MODE_OUT_2MHZ;  // PWM edges: less EMI
constexpr uint32_t kAfPpFast = GPIO_CNF_AF_PP | GPIO_MODE_OUT_50MHZ;
constexpr uint32_t kAfOd = GPIO_CNF_AF_OD | GPIO_MODE_OUT_10MHZ;

// Only init() and the I2C recovery (both main context) touch CRL/CRH, so no masking.
void pin_mode(GpioRegs& port, uint32_t pin, uint32_t cfg) {
    volatile uint32_t& cr = pin < 8 ? port.CRL : port.CRH;
    const uint32_t shift = (pin & 7u) * 4u;
    cr = (cr & ~(GPIO_CR_FIELD_Msk << shift)) | (cfg << shift);
}

void pin_pull_up(GpioRegs& port, uint32_t pin) {
    port.BSRR = bit(pin);
    pin_mode(port, pin, kInPull);
}

// ------------------------------------------------------------------ now_us: SysTick at 1 kHz
constexpr uint32_t kUsPerMs = 1000;
constexpr uint32_t kSysTickHz = 1000;
constexpr uint32_t kPrioUsart2 = 1, kPrioSysTick = 2, kPrioTim2 = 3;

volatile uint32_t g_systick_us;  // microseconds at the last SysTick wrap; wraps mod 2^32 like now_us
uint32_t g_systick_load;

void systick_init() {
    g_systick_load = g_sysclk_hz / kSysTickHz - 1;
    SysTick->LOAD = g_systick_load;
    SysTick->VAL = 0;
    SCB->SHPR3 = (SCB->SHPR3 & ~(0xFFu << SCB_SHPR3_PRI_15_Pos)) |
                 (kPrioSysTick << (8u - NVIC_PRIO_BITS) << SCB_SHPR3_PRI_15_Pos);
    SysTick->CTRL = SysTick_CTRL_CLKSOURCE | SysTick_CTRL_TICKINT | SysTick_CTRL_ENABLE;
}

// ------------------------------------------------------------------ control tick: TIM2 at 10 Hz
constexpr uint32_t kTickHz = 10;
constexpr uint32_t kTickCountHz = 10000;  // PSC fits 16 bits down to an 8 MHz clock

volatile bool g_tick;
volatile uint32_t g_missed_ticks;

void tick_init() {
    TIM2->PSC = g_sysclk_hz / kTickCountHz - 1;
    TIM2->ARR = kTickCountHz / kTickHz - 1;
    TIM2->CR1 = TIM_CR1_URS;  // UG below loads PSC without raising an update interrupt
    TIM2->EGR = TIM_EGR_UG;
    TIM2->SR = 0;
    TIM2->DIER = TIM_DIER_UIE;
    nvic_enable(TIM2_IRQn, kPrioTim2);
    TIM2->CR1 = TIM_CR1_URS | TIM_CR1_CEN;
}

// ------------------------------------------------------------------ belt motor and tray servo PWM
constexpr uint32_t kMotorPwmHz = 20000;
constexpr uint32_t kServoHz = 50;
constexpr uint32_t kServoPeriodUs = kHzPerMhz / kServoHz;  // TIM1 counts microseconds
constexpr uint32_t kServoClosedUs = 1000;
constexpr uint32_t kServoReleaseUs = 2000;
static_assert(kServoReleaseUs < kServoPeriodUs && kServoPeriodUs <= 0x10000);

uint32_t g_motor_period;  // TIM3 counts per PWM period (ARR + 1): 3600 at 72 MHz
board::MotorLease g_motor_lease;

// Force-inactive, not CCR1 = 0: the mode acts on the pin at once (OC1M is not preloaded, CCR1 is,
// so a zero duty would wait for the period's end) and a stray CCR1 write cannot revive the
// motor; only drive(), which renews the lease, puts the channel back in PWM mode.
void motor_cut() { TIM3->CCMR1 = TIM_CCMR1_OC1M_FORCE_LOW | TIM_CCMR1_OC1PE; }

void pwm_channel1(TimRegs& t, uint32_t psc, uint32_t period, uint32_t ccr) {
    t.PSC = psc;
    t.ARR = period - 1;
    t.CCR1 = ccr;
    t.CCMR1 = TIM_CCMR1_OC1M_PWM1 | TIM_CCMR1_OC1PE;  // preload: a new duty starts with a period
    t.CCER = TIM_CCER_CC1E;
    t.CR1 = TIM_CR1_ARPE;
    t.EGR = TIM_EGR_UG;
    t.CR1 = TIM_CR1_ARPE | TIM_CR1_CEN;
}

void pwm_init() {
    g_motor_period = g_sysclk_hz / kMotorPwmHz;
    pwm_channel1(*TIM3, 0, g_motor_period, 0);
    TIM1->BDTR = TIM_BDTR_MOE;  // the advanced timer's outputs stay off without it
    pwm_channel1(*TIM1, g_sysclk_hz / kHzPerMhz - 1, kServoPeriodUs, kServoClosedUs);
    pin_mode(*GPIOA, kPinMotor, kAfPpSlow);
    pin_mode(*GPIOA, kPinServo, kAfPpSlow);
}

// ------------------------------------------------------------------ belt encoder: TIM4 encoder mode 3
constexpr uint32_t kEncoderFilter = 0x6;  // IC1F/IC2F: f_DTS/4, N = 6, ~0.33 us at 72 MHz

uint16_t g_encoder_last;

void encoder_init() {
    pin_pull_up(*GPIOB, kPinEncA);
    pin_pull_up(*GPIOB, kPinEncB);
    TIM4->CCMR1 = TIM_CCMR1_CC1S_TI1 | (kEncoderFilter << TIM_CCMR1_IC1F_Pos) | TIM_CCMR1_CC2S_TI2 |
                  (kEncoderFilter << TIM_CCMR1_IC2F_Pos);
    TIM4->CCER = 0;  // both inputs non-inverted
    TIM4->SMCR = TIM_SMCR_SMS_ENCODER3;
    TIM4->ARR = 0xFFFF;
    TIM4->CR1 = TIM_CR1_CEN;
    g_encoder_last = static_cast<uint16_t>(TIM4->CNT);
}

// ------------------------------------------------------------------ RS-485: USART2
constexpr uint32_t kBusRxRing = 256;  // a whole RTU frame
constexpr uint16_t kBusTxBytes = 256;
static_assert((kBusRxRing & (kBusRxRing - 1)) == 0, "free-running indices need a power of two");

// Ring of received bytes: g_rx_head is written by the ISR only, g_rx_tail by bus_receive only.
// Two arrays instead of {byte, time} structs: the padding would cost 768 bytes of RAM. The
// arrival times keep their low 16 bits (512 B less RAM, for the calibration recorder):
// bus_receive() restores the full time from now, which is exact while a byte waits less than
// 65 ms in the ring; the main loop takes them every pass and the slowest tick is ~3 ms (a
// flash page erase, ~40 ms, stalls the ISR as well).
volatile uint8_t g_rx_byte[kBusRxRing];
volatile uint16_t g_rx_at_us[kBusRxRing];
volatile uint32_t g_rx_head, g_rx_tail;
volatile uint32_t g_bus_rx_errors;   // framing, noise, overrun, parity: byte dropped
volatile uint32_t g_bus_rx_dropped;  // ring full

uint8_t g_tx_buf[kBusTxBytes];  // written by bus_send while idle, read by the ISR
volatile uint16_t g_tx_len, g_tx_pos;
volatile bool g_tx_busy, g_tx_sent, g_bus_open;

// ------------------------------------------------------------------ HX711 on PB12/PB13
// Interrupts are masked while SCK is high, and only then: SCK high beyond 60 us powers the chip
// down, SCK low has no upper limit. Each masked stretch is ~1.5 us, where masking the whole
// 25-pulse read (~80 us with 1 us phases) would come close to a character time at 115200 baud.
class Hx711Gpio final : public board::Hx711Pins {
public:
    void set_sck(bool high) override {
        if (high) {
            if (!masked_) primask_ = irq_save();
            masked_ = true;
            GPIOB->BSRR = bit(kPinSck);
        } else {
            GPIOB->BRR = bit(kPinSck);
            if (masked_) irq_restore(primask_);
            masked_ = false;
        }
    }
    bool read_dout() override { return (GPIOB->IDR & bit(kPinDout)) != 0; }
    void delay_us(uint32_t us) override { spin_us(us); }

private:
    uint32_t primask_ = 0;
    bool masked_ = false;
};
Hx711Gpio g_hx711;

// ------------------------------------------------------------------ I2C2 master (polled) for the BNO055
// 400 kHz fast mode: the 38-byte burst then takes ~1 ms of the tick instead of ~4 ms.
constexpr uint32_t kI2cHz = 400000;
constexpr uint32_t kI2cCcrMin = 4;
constexpr uint32_t kI2cTriseMaxNs = 300;     // fast mode t_r
constexpr uint32_t kI2cFlagTimeoutUs = 500;  // a byte is 23 us; the BNO055 stretches SCL at times
constexpr uint32_t kI2cRecoveryClocks = 9;
constexpr uint32_t kI2cRecoveryHalfUs = 5;  // 100 kHz while bit-banging
constexpr uint32_t kI2cErrors = I2C_SR1_AF | I2C_SR1_ARLO | I2C_SR1_BERR;
constexpr uint8_t kI2cRead = 1;

void i2c_setup() {
    const uint32_t pclk_mhz = pclk1_hz() / kHzPerMhz;
    I2C2->CR1 = 0;  // CCR and TRISE are written with PE = 0 only
    I2C2->CR2 = pclk_mhz & I2C_CR2_FREQ_Msk;
    uint32_t ccr = (pclk1_hz() + 3 * kI2cHz - 1) / (3 * kI2cHz);  // t_low + t_high = 3 CCR; round up: never fast
    if (ccr < kI2cCcrMin) ccr = kI2cCcrMin;
    I2C2->CCR = I2C_CCR_FS | ccr;
    I2C2->TRISE = pclk_mhz * kI2cTriseMaxNs / 1000 + 1;
    I2C2->CR1 = I2C_CR1_PE;
}

// Frees a slave that holds SDA low (a transfer cut by our reset or a glitch): up to 9 clocks
// until it lets go, a STOP, then a software reset of the peripheral, which also clears a BUSY
// flag stuck by the analog-filter glitch of the ES096 errata.
void i2c_recover() {
    if ((I2C2->SR2 & I2C_SR2_MSL) != 0) {
        I2C2->CR1 |= I2C_CR1_STOP;
        (void)wait_reg(I2C2->CR1, I2C_CR1_STOP, 0, kI2cFlagTimeoutUs);
    }
    I2C2->CR1 = 0;
    GpioRegs& gb = *GPIOB;
    gb.BSRR = bit(kPinScl) | bit(kPinSda);
    pin_mode(gb, kPinScl, kOutOd);
    pin_mode(gb, kPinSda, kOutOd);
    spin_us(kI2cRecoveryHalfUs);
    for (uint32_t i = 0; i < kI2cRecoveryClocks && (gb.IDR & bit(kPinSda)) == 0; ++i) {
        gb.BRR = bit(kPinScl);
        spin_us(kI2cRecoveryHalfUs);
        gb.BSRR = bit(kPinScl);
        (void)wait_reg(gb.IDR, bit(kPinScl), bit(kPinScl), kI2cFlagTimeoutUs);  // clock stretching
        spin_us(kI2cRecoveryHalfUs);
    }
    gb.BRR = bit(kPinScl);  // STOP: SDA rises while SCL is high
    spin_us(kI2cRecoveryHalfUs);
    gb.BRR = bit(kPinSda);
    spin_us(kI2cRecoveryHalfUs);
    gb.BSRR = bit(kPinScl);
    spin_us(kI2cRecoveryHalfUs);
    gb.BSRR = bit(kPinSda);
    spin_us(kI2cRecoveryHalfUs);
    pin_mode(gb, kPinScl, kAfOd);
    pin_mode(gb, kPinSda, kAfOd);
    I2C2->CR1 = I2C_CR1_SWRST;
    I2C2->CR1 = 0;
    i2c_setup();
}

// Waits for an SR1 event; a NACK, lost arbitration or bus error ends it at once.
bool i2c_wait(uint32_t sr1_flag) {
    Deadline d(kI2cFlagTimeoutUs);
    for (;;) {
        const uint32_t sr1 = I2C2->SR1;
        if ((sr1 & sr1_flag) != 0) return true;
        if ((sr1 & kI2cErrors) != 0 || d.expired()) return false;
    }
}

// (Repeated) START and the address byte, up to ADDR set (not yet cleared: the receive
// sequences differ in what they do before). `cr1_bits` are ACK/POS for the read phase, set
// in the same write as START because CR1 must not be written again until START clears.
bool i2c_address(uint8_t addr_rw, uint32_t cr1_bits) {
    I2C2->CR1 = (I2C2->CR1 & ~(I2C_CR1_ACK | I2C_CR1_POS)) | cr1_bits | I2C_CR1_START;
    if (!i2c_wait(I2C_SR1_SB)) return false;
    I2C2->DR = addr_rw;
    return i2c_wait(I2C_SR1_ADDR);
}

bool i2c_put(uint8_t b) {
    if (!i2c_wait(I2C_SR1_TXE)) return false;
    I2C2->DR = b;
    return true;
}

// START, address + W, the register; returns with BTF set (the register byte acknowledged).
bool i2c_select(uint8_t addr, uint8_t reg) {
    if (!wait_reg(I2C2->SR2, I2C_SR2_BUSY, 0, kI2cFlagTimeoutUs)) return false;
    if (!i2c_address(static_cast<uint8_t>(addr << 1), 0)) return false;
    (void)I2C2->SR2;  // SR1 then SR2 clears ADDR
    return i2c_put(reg) && i2c_wait(I2C_SR1_BTF);
}

bool i2c_stopped() { return wait_reg(I2C2->CR1, I2C_CR1_STOP, 0, kI2cFlagTimeoutUs); }

uint8_t i2c_dr() { return static_cast<uint8_t>(I2C2->DR); }

bool i2c_write_raw(uint8_t addr, uint8_t reg, uint8_t value) {
    if (!i2c_select(addr, reg) || !i2c_put(value) || !i2c_wait(I2C_SR1_BTF)) return false;
    I2C2->CR1 |= I2C_CR1_STOP;
    return i2c_stopped();
}

// Master receiver, RM0008 26.3.3 and AN2824. The masked stretches are the events that must
// land before the byte on the wire ends (ES096: a STOP or ACK clear delayed by an interrupt
// costs an extra byte or a wrong one).
bool i2c_read_raw(uint8_t addr, uint8_t reg, uint8_t* buf, uint32_t n) {
    if (n == 0 || !i2c_select(addr, reg)) return false;
    const uint8_t addr_r = static_cast<uint8_t>(addr << 1 | kI2cRead);
    if (n == 1) {
        if (!i2c_address(addr_r, 0)) return false;  // ACK = 0: the only byte gets a NACK
        const uint32_t m = irq_save();
        (void)I2C2->SR2;
        I2C2->CR1 |= I2C_CR1_STOP;
        irq_restore(m);
        if (!i2c_wait(I2C_SR1_RXNE)) return false;
        buf[0] = i2c_dr();
    } else if (n == 2) {
        // POS: the ACK bit (cleared right after ADDR) applies to the second byte, not the first.
        if (!i2c_address(addr_r, I2C_CR1_ACK | I2C_CR1_POS)) return false;
        uint32_t m = irq_save();
        (void)I2C2->SR2;
        I2C2->CR1 &= ~I2C_CR1_ACK;
        irq_restore(m);
        if (!i2c_wait(I2C_SR1_BTF)) return false;  // byte 1 in DR, byte 2 in the shift register
        m = irq_save();
        I2C2->CR1 |= I2C_CR1_STOP;
        buf[0] = i2c_dr();
        irq_restore(m);
        buf[1] = i2c_dr();
    } else {
        if (!i2c_address(addr_r, I2C_CR1_ACK)) return false;
        (void)I2C2->SR2;
        for (uint32_t i = 0; i < n - 3; ++i) {
            if (!i2c_wait(I2C_SR1_RXNE)) return false;
            buf[i] = i2c_dr();
        }
        if (!i2c_wait(I2C_SR1_BTF)) return false;  // N-2 in DR, N-1 in the shift register, SCL held
        I2C2->CR1 &= ~I2C_CR1_ACK;                 // byte N will be NACKed
        const uint32_t m = irq_save();
        buf[n - 3] = i2c_dr();  // releases SCL: byte N starts
        I2C2->CR1 |= I2C_CR1_STOP;
        buf[n - 2] = i2c_dr();
        irq_restore(m);
        if (!i2c_wait(I2C_SR1_RXNE)) return false;
        buf[n - 1] = i2c_dr();
    }
    const bool stopped = i2c_stopped();
    I2C2->CR1 &= ~I2C_CR1_POS;
    return stopped;
}

bool i2c_write(uint8_t addr, uint8_t reg, uint8_t value) {
    if (i2c_write_raw(addr, reg, value)) return true;
    i2c_recover();
    return false;
}

bool i2c_read(uint8_t addr, uint8_t reg, uint8_t* buf, uint32_t n) {
    if (i2c_read_raw(addr, reg, buf, n)) return true;
    i2c_recover();
    return false;
}

// ------------------------------------------------------------------ BNO055
constexpr uint8_t kBnoChipIdValue = 0xA0;
constexpr uint8_t kBnoUnitSel = 0x3B;
constexpr uint8_t kBnoOprMode = 0x3D;
constexpr uint8_t kBnoModeConfig = 0x00;
constexpr uint8_t kBnoModeNdof = 0x0C;
constexpr uint8_t kBnoUnitsSi = 0x00;        // m/s^2, dps, degrees (what bno055_decode_block scales)
constexpr uint32_t kBnoToConfigUs = 19000;   // any mode -> CONFIG (datasheet table 3-6)
constexpr uint32_t kBnoFromConfigUs = 7000;  // CONFIG -> any mode
constexpr uint32_t kBnoRetryUs = 1000000;
constexpr uint32_t kBnoInitWaitMs = 40;  // both mode switches, at boot only
constexpr uint8_t kBnoMaxFailures = 10;  // a second of failed reads: start over
// OPR_MODE is re-read once a second: a BNO055 that reset itself comes back in CONFIG mode,
// still answering, with data registers that no longer move.
constexpr uint8_t kBnoModeCheckReads = 10;
constexpr uint8_t kBnoOprModeMsk = 0x0F;
constexpr uint8_t kBnoAddrs[] = {board::bno055::kAddrLow, board::bno055::kAddrHigh};

// Init as a state machine so that read_sensors never waits out a mode switch.
enum class ImuState : uint8_t { kAbsent, kConfigMode, kFusionStarting, kReady };
struct Imu {
    uint32_t since_us = 0;  // last attempt (kAbsent) or the last mode write
    ImuState state = ImuState::kAbsent;
    uint8_t addr = board::bno055::kAddrLow;
    uint8_t failures = 0;
    uint8_t reads = 0;  // good bursts since OPR_MODE was last checked
    bool tried = false;
};
Imu g_imu;

// CHIP_ID at either COM3 address, then CONFIG mode (and page 0, should a reset of ours have
// left it on page 1).
bool imu_begin() {
    for (const uint8_t addr : kBnoAddrs) {
        uint8_t id = 0;
        if (i2c_read(addr, board::bno055::kChipId, &id, 1) && id == kBnoChipIdValue) {
            g_imu.addr = addr;
            return i2c_write(addr, board::bno055::kPageId, 0) && i2c_write(addr, kBnoOprMode, kBnoModeConfig);
        }
    }
    return false;
}

void imu_service(uint32_t now) {
    const uint32_t since = now - g_imu.since_us;
    switch (g_imu.state) {
        case ImuState::kAbsent:
            if (g_imu.tried && since < kBnoRetryUs) return;
            g_imu.tried = true;
            g_imu.since_us = now;
            if (imu_begin()) g_imu.state = ImuState::kConfigMode;
            return;
        case ImuState::kConfigMode:
            if (since < kBnoToConfigUs) return;
            g_imu.since_us = now;
            g_imu.state =
                i2c_write(g_imu.addr, kBnoUnitSel, kBnoUnitsSi) && i2c_write(g_imu.addr, kBnoOprMode, kBnoModeNdof)
                    ? ImuState::kFusionStarting
                    : ImuState::kAbsent;
            return;
        case ImuState::kFusionStarting:
            if (since < kBnoFromConfigUs) return;
            g_imu.failures = 0;
            g_imu.state = ImuState::kReady;
            return;
        case ImuState::kReady: return;
    }
}

bool imu_poll(SensorSample& s) {
    const uint32_t now = now_us();
    if (g_imu.state != ImuState::kReady) {
        imu_service(now);
        return false;
    }
    uint8_t raw[board::bno055::kBlockBytes];
    if (!i2c_read(g_imu.addr, board::bno055::kBlockFirst, raw, sizeof raw)) {
        if (++g_imu.failures >= kBnoMaxFailures) {
            g_imu.state = ImuState::kAbsent;
            g_imu.since_us = now;
        }
        return false;
    }
    g_imu.failures = 0;
    if (++g_imu.reads >= kBnoModeCheckReads) {
        g_imu.reads = 0;
        uint8_t mode = kBnoModeNdof;
        if (i2c_read(g_imu.addr, kBnoOprMode, &mode, 1) && (mode & kBnoOprModeMsk) != kBnoModeNdof) {
            g_imu.state = ImuState::kAbsent;
            g_imu.tried = false;  // set it up again on the next call
            return false;
        }
    }
    board::Bno055Data d;
    board::bno055_decode_block(raw, &d);
    s.pitch_rad = d.pitch_rad;
    s.roll_rad = d.roll_rad;
    s.gyro_rad_s[0] = d.gyro_rad_s.x;
    s.gyro_rad_s[1] = d.gyro_rad_s.y;
    s.gyro_rad_s[2] = d.gyro_rad_s.z;
    s.accel_m_s2[0] = d.accel_m_s2.x;
    s.accel_m_s2[1] = d.accel_m_s2.y;
    s.accel_m_s2[2] = d.accel_m_s2.z;
    return true;
}

// ------------------------------------------------------------------ reset cause, watchdog
ResetCause take_reset_cause() {
    const uint32_t csr = RCC->CSR;
    RCC->CSR = csr | RCC_CSR_RMVF;  // keeps LSION as it was
    // NRST is driven low by every internal reset, so PINRSTF comes with all of them: check it last.
    if ((csr & (RCC_CSR_IWDGRSTF | RCC_CSR_WWDGRSTF)) != 0) return ResetCause::kWatchdog;
    if ((csr & RCC_CSR_SFTRSTF) != 0) return ResetCause::kSoftware;
    // POR and PDR share PORRSTF: the F103 has no brown-out flag, a supply dip reads as power-on.
    if ((csr & RCC_CSR_PORRSTF) != 0) return ResetCause::kPowerOn;
    // LPWRRSTF: Stop/Standby entered with nRST_STOP/nRST_STDBY = 0; this firmware never does.
    if ((csr & RCC_CSR_LPWRRSTF) != 0) return ResetCause::kUnknown;
    if ((csr & RCC_CSR_PINRSTF) != 0) return ResetCause::kPin;
    return ResetCause::kUnknown;
}

// LSI 40 kHz / 32 = 1.25 kHz: 625 counts = 0.5 s (0.33 .. 0.67 s over the LSI's 30 .. 60 kHz).
constexpr uint32_t kIwdgReload = 625;
constexpr uint32_t kIwdgUpdateUs = 1000;  // PR/RLR reach the LSI domain in <= 5 LSI periods

// ------------------------------------------------------------------ flash journal pages 48..63
// The linker script keeps the image out of these pages (its STORAGE region).
constexpr uintptr_t kJournalBase = 0x0800C000;
constexpr uint16_t kJournalPages = kStoragePages;
constexpr uint32_t kJournalBytes = kJournalPages * board::FlashDevice::kPageBytes;
constexpr uintptr_t kFlashBase = 0x08000000;
constexpr uintptr_t kFlashEnd = 0x08010000;  // 64 KB
static_assert(kJournalBase + kJournalBytes == kFlashEnd);
constexpr uint32_t kFlashEraseUs = 100000;  // t_ERASE 40 ms max
constexpr uint32_t kFlashProgramUs = 1000;  // t_PROG 70 us max
constexpr uint32_t kFlashSrFlags = FLASH_SR_EOP | FLASH_SR_PGERR | FLASH_SR_WRPRTERR;
constexpr uint32_t kErasedWord = 0xFFFFFFFFu;

const volatile uint32_t* word_at(uintptr_t addr) { return reinterpret_cast<const volatile uint32_t*>(addr); }

bool flash_unlock() {
    // Keys only when locked (as ST's HAL does): a wrong key sequence locks the FPEC until reset.
    if ((FLASH->CR & FLASH_CR_LOCK) != 0) {
        FLASH->KEYR = FLASH_KEY1;
        FLASH->KEYR = FLASH_KEY2;
    }
    FLASH->SR = kFlashSrFlags;
    return (FLASH->CR & FLASH_CR_LOCK) == 0;
}

// Ends an erase or a program: waits out BSY, clears the flags, relocks. The caller verifies the
// result by reading back, as RM0008 prescribes; EOP is only cleared, not required, so the check
// does not hinge on it.
bool flash_finish(uint32_t timeout_us) {
    (void)FLASH->SR;  // a dummy read first: BSY may rise a cycle after STRT or the write
    const bool idle = wait_reg(FLASH->SR, FLASH_SR_BSY, 0, timeout_us);
    const uint32_t sr = FLASH->SR;
    FLASH->SR = kFlashSrFlags;
    FLASH->CR = FLASH_CR_LOCK;  // also drops PER / PG
    return idle && (sr & (FLASH_SR_PGERR | FLASH_SR_WRPRTERR)) == 0;
}

// One half-word at `abs_addr`, checked by reading it back.
bool flash_program(uintptr_t abs_addr, uint16_t value) {
    if (!flash_unlock()) return false;
    volatile uint16_t* const p = reinterpret_cast<volatile uint16_t*>(abs_addr);
    FLASH->CR |= FLASH_CR_PG;
    *p = value;  // a half-word store: anything else is a bus error while PG is set
    return flash_finish(kFlashProgramUs) && *p == value;
}

// Interrupts stay enabled: the CPU fetches code and vectors from the flash it is writing and
// simply stalls (up to 40 ms per page erase, 70 us per half-word). Meanwhile UART bytes can be
// lost and SysTick keeps at most one pending tick, so now_us() falls behind by the stall; both
// are accepted for a journal that erases a page rarely.
class InternalFlash final : public board::FlashDevice {
public:
    uint16_t page_count() const override { return kJournalPages; }

    bool erase_page(uint16_t page) override {
        if (page >= page_count() || !flash_unlock()) return false;
        const uintptr_t addr = kJournalBase + static_cast<uintptr_t>(page) * kPageBytes;
        FLASH->CR |= FLASH_CR_PER;
        FLASH->AR = addr;
        FLASH->CR |= FLASH_CR_STRT;
        bool ok = flash_finish(kFlashEraseUs);
        for (uintptr_t a = addr; ok && a < addr + kPageBytes; a += sizeof(uint32_t)) ok = *word_at(a) == kErasedWord;
        return ok;
    }

    bool program_halfword(uint32_t addr, uint16_t value) override {
        if ((addr & 1u) != 0 || addr >= kJournalBytes) return false;
        return flash_program(kJournalBase + addr, value);
    }

    void read(uint32_t addr, void* buf, uint32_t n_bytes) const override {
        if (addr > kJournalBytes || n_bytes > kJournalBytes - addr) {
            memset(buf, 0xFF, n_bytes);  // outside the region reads as erased
            return;
        }
        __asm volatile("" ::: "memory");  // the flash changed behind the compiler's back
        memcpy(buf, reinterpret_cast<const void*>(kJournalBase + addr), n_bytes);
    }
};
InternalFlash g_flash;

bool g_boot_confirmed = false;  // this start was confirmed (or there is nothing to confirm)
bool g_answered = false;        // a reply frame went out since the last bus_sent()

// After the first reply that left the unit: the gateway can reach this application, so the
// bootloader's count of unconfirmed starts ends here (one half-word program, ~70 us).
void confirm_boot_once() {
    if (g_boot_confirmed) return;
    g_boot_confirmed = true;
    if (reinterpret_cast<uintptr_t>(&_app_after_boot) == 0) return;
    // page 8 read where it is mapped, programmed with the journal's sequence (one half-word)
    const uint32_t a = feeder::boot::confirmation_addr(feeder::boot::count_slots([](uint16_t i, uint16_t* slot) {
        memcpy(slot, reinterpret_cast<const void*>(kFlashBase + feeder::boot::kBootSlotsAddr + i * 4u), 4);
    }));
    // a failed program is counted again at the next start: the safe side
    if (a != 0) (void)flash_program(kFlashBase + a, 0x0000);
}

// The transmitter's next step, from the USART2 interrupt or from the main loop (bus_sent()),
// never both at once (the loop calls it masked): a byte into DR while TXE, the driver released
// at TC. On the chip the interrupt does it, at once. Polled too because QEMU's stm32f2xx USART
// (7.2) raises its interrupt for received bytes only, never for TXE or TC: the board image then
// sends from the loop. The loop's pass never releases DE early either: only TC does it.
void bus_tx_service(uint32_t sr) {
    uint32_t cr1 = USART2->CR1;
    // several bytes when DR empties at once (the emulator's synchronous DR; the chip's DR
    // takes one byte more while the shift register is busy)
    while ((cr1 & USART_CR1_TXEIE) != 0 && (sr & USART_SR_TXE) != 0) {
        const uint16_t pos = g_tx_pos;
        USART2->DR = g_tx_buf[pos];
        g_tx_pos = static_cast<uint16_t>(pos + 1);
        // Last byte in DR: wait for TC, i.e. until its stop bit has left the shift register.
        if (pos + 1 >= g_tx_len) {
            cr1 = (cr1 & ~USART_CR1_TXEIE) | USART_CR1_TCIE;
            USART2->CR1 = cr1;
            return;  // TC of an earlier byte may still read set: look again at the next pass
        }
        sr = USART2->SR;
    }
    if ((cr1 & USART_CR1_TCIE) != 0 && (sr & USART_SR_TC) != 0) {
        GPIOA->BRR = bit(kPinDe);
        USART2->CR1 = (cr1 & ~USART_CR1_TCIE) | USART_CR1_RE;
        g_tx_busy = false;
        g_tx_sent = true;
    }
}

// ------------------------------------------------------------------ sensors
SensorSample g_sample;  // persists: values without news keep the last reading

}  // namespace

// ------------------------------------------------------------------ interrupt handlers
extern "C" void SysTick_Handler() noexcept { g_systick_us = g_systick_us + kUsPerMs; }

extern "C" void TIM2_IRQHandler() noexcept {
    TIM2->SR = ~TIM_SR_UIF;  // first: a clear at the very end may not land before the return and re-enters
    if (g_tick) g_missed_ticks = g_missed_ticks + 1;
    g_tick = true;
    if (g_motor_lease.spend()) motor_cut();  // the loop has not driven for two periods
}

extern "C" void USART2_IRQHandler() noexcept {
    const uint32_t sr = USART2->SR;
    if ((sr & (USART_SR_RXNE | USART_SR_ORE)) != 0) {
        const uint8_t b = static_cast<uint8_t>(USART2->DR);  // SR then DR also clears ORE/FE/NE/PE
        const uint32_t head = g_rx_head;
        if ((sr & (USART_SR_ORE | USART_SR_FE | USART_SR_NE | USART_SR_PE)) != 0) {
            g_bus_rx_errors = g_bus_rx_errors + 1;
        } else if (head - g_rx_tail >= kBusRxRing) {
            g_bus_rx_dropped = g_bus_rx_dropped + 1;
        } else {
            g_rx_byte[head % kBusRxRing] = b;
            g_rx_at_us[head % kBusRxRing] = static_cast<uint16_t>(now_us());
            g_rx_head = head + 1;
        }
    }
    bus_tx_service(sr);
}

// ------------------------------------------------------------------ feeder::hal
ResetCause init() {
    CoreDebug->DEMCR |= CoreDebug_DEMCR_TRCENA;  // DWT first: every bounded wait counts its cycles
    DWT->CYCCNT = 0;
    DWT->CTRL |= DWT_CTRL_CYCCNTENA;
    const ResetCause cause = take_reset_cause();

    // Outputs safe before anything slow: motor gate, servo line and DE driven low as plain GPIO.
    RCC->APB2ENR |= RCC_APB2ENR_IOPAEN | RCC_APB2ENR_IOPBEN;
    GPIOA->BRR = bit(kPinDe) | bit(kPinMotor) | bit(kPinServo);
    pin_mode(*GPIOA, kPinDe, kOutPp);
    pin_mode(*GPIOA, kPinMotor, kOutPp);
    pin_mode(*GPIOA, kPinServo, kOutPp);

    clock_init();
    RCC->APB2ENR |= RCC_APB2ENR_TIM1EN;
    RCC->APB1ENR |=
        RCC_APB1ENR_TIM2EN | RCC_APB1ENR_TIM3EN | RCC_APB1ENR_TIM4EN | RCC_APB1ENR_USART2EN | RCC_APB1ENR_I2C2EN;
    (void)RCC->APB1ENR;  // the enable has reached the bus before the first peripheral write

    pwm_init();  // motor off, tray closed, then the pins go to the timers
    encoder_init();

    GPIOB->BRR = bit(kPinSck);  // SCK low also wakes an HX711 left powered down by a reset mid-read
    pin_mode(*GPIOB, kPinSck, kOutPp);
    pin_pull_up(*GPIOB, kPinDout);

    pin_mode(*GPIOA, kPinTx, kAfPpFast);
    pin_pull_up(*GPIOA, kPinRx);
    nvic_enable(USART2_IRQn, kPrioUsart2);  // USART2 stays disabled until bus_open()

    systick_init();

    // The recovery doubles as the I2C init (it leaves the pins on the peripheral): it also frees
    // a BNO055 that our reset cut off mid-read.
    i2c_recover();
    imu_service(now_us());
    for (uint32_t ms = 0; ms < kBnoInitWaitMs && g_imu.state != ImuState::kAbsent && g_imu.state != ImuState::kReady;
         ++ms) {
        spin_us(kUsPerMs);
        imu_service(now_us());
    }

    tick_init();
    return cause;
}

// SysTick counts down from LOAD; the sub-millisecond part is how far it got. A wrap whose
// interrupt has not run yet (we are masked, or in a handler above SysTick) shows as PENDSTSET.
uint32_t now_us() {
    const uint32_t m = irq_save();
    uint32_t base = g_systick_us;
    uint32_t val = SysTick->VAL;
    if ((SCB->ICSR & SCB_ICSR_PENDSTSET) != 0) {
        base += kUsPerMs;
        val = SysTick->VAL;  // re-read: the first read may predate the wrap
    }
    irq_restore(m);
    return base + (g_systick_load - val) / g_cycles_per_us;
}

bool take_tick() {
    const uint32_t m = irq_save();
    const bool t = g_tick;
    g_tick = false;
    irq_restore(m);
    return t;
}

uint32_t missed_ticks() { return g_missed_ticks; }

void idle() { __asm volatile("wfi"); }

SensorSample read_sensors() {
    // Only a conversion already waiting (timeout 0): the HX711 makes one per 100 ms at 10 SPS.
    board::Hx711Timing t;
    t.timeout_us = 0;
    int32_t counts = 0;
    const bool load_ok = board::hx711_read(g_hx711, board::Hx711Gain::kA128, &counts, t) == board::Hx711Status::kOk;
    g_sample.load_new = load_ok;
    if (load_ok) g_sample.load_counts = counts;

    g_sample.imu_new = imu_poll(g_sample);

    // 16-bit hardware count widened by its signed step: fine while the belt moves < 32768 counts per call.
    const uint16_t cnt = static_cast<uint16_t>(TIM4->CNT);
    g_sample.encoder_counts += static_cast<uint32_t>(static_cast<int32_t>(static_cast<int16_t>(cnt - g_encoder_last)));
    g_encoder_last = cnt;
    return g_sample;
}

void drive(const ActuatorCommand& cmd) {
    g_motor_lease.renew();  // first: the tick interrupt must not cut the duty written below
    float duty = cmd.motor_duty;
    if (!(duty > 0.0f)) duty = 0.0f;  // NaN too
    if (duty > 1.0f) duty = 1.0f;
    TIM3->CCR1 = static_cast<uint32_t>(duty * static_cast<float>(g_motor_period) + 0.5f);
    TIM3->CCMR1 = TIM_CCMR1_OC1M_PWM1 | TIM_CCMR1_OC1PE;  // back from a dead-man cut, if there was one
    TIM1->CCR1 = cmd.release ? kServoReleaseUs : kServoClosedUs;
}

void safe_outputs() {
    TIM3->CCR1 = 0;
    TIM3->EGR = TIM_EGR_UG;  // motor off now, not at the end of the period (the servo finishes its pulse)
    TIM1->CCR1 = kServoClosedUs;
}

void bus_open(uint32_t baud) {
    if (baud == 0) return;
    USART2->CR1 = 0;  // no interrupt from here on: the state below is ours alone
    GPIOA->BRR = bit(kPinDe);
    g_tx_busy = false;
    g_tx_sent = false;
    g_rx_tail = g_rx_head;
    USART2->BRR = (pclk1_hz() + baud / 2) / baud;  // 12.4 fixed point USARTDIV = f_PCLK1 / (16 baud)
    (void)USART2->SR;
    (void)USART2->DR;  // drop a stale byte and its error flags
    USART2->CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;  // 8N1
    g_bus_open = true;
}

bool bus_receive(uint8_t* byte, uint32_t* at_us) {
    const uint32_t tail = g_rx_tail;
    if (tail == g_rx_head) return false;
    *byte = g_rx_byte[tail % kBusRxRing];
    const uint32_t now = now_us();
    // the byte's age modulo 2^16 us, taken back from now (unsigned arithmetic wraps as the clock does)
    *at_us = now - static_cast<uint16_t>(static_cast<uint16_t>(now) - g_rx_at_us[tail % kBusRxRing]);
    g_rx_tail = tail + 1;  // after the reads: the slot is the ISR's again
    return true;
}

bool bus_send(const uint8_t* data, uint16_t n) {
    if (!g_bus_open || g_tx_busy || n > kBusTxBytes) return false;
    if (n == 0) {
        g_tx_sent = true;
        return true;
    }
    memcpy(g_tx_buf, data, n);
    g_answered = true;
    g_tx_len = n;
    g_tx_pos = 0;
    g_tx_busy = true;
    GPIOA->BSRR = bit(kPinDe);
    const uint32_t m = irq_save();  // also orders the buffer stores before the interrupt enable
    USART2->SR = ~USART_SR_TC;      // rc_w0; TC rises again only after the last byte
    // RE off while driving the line: a transceiver whose RO stays on would echo the frame.
    USART2->CR1 = (USART2->CR1 & ~USART_CR1_RE) | USART_CR1_TXEIE;
    irq_restore(m);
    return true;
}

bool bus_sent() {
    if (g_tx_busy) {
        const uint32_t m = irq_save();
        bus_tx_service(USART2->SR);
        irq_restore(m);
    }
    if (!g_tx_sent) return false;
    g_tx_sent = false;  // the ISR sets it once per frame and only after bus_send, so no race
    if (g_answered) confirm_boot_once();
    return true;
}

void watchdog_start() {
    IWDG->KR = IWDG_KR_START;  // also starts the LSI
    IWDG->KR = IWDG_KR_UNLOCK;
    IWDG->PR = IWDG_PR_DIV32;
    IWDG->RLR = kIwdgReload;
    (void)wait_reg(IWDG->SR, IWDG_SR_PVU | IWDG_SR_RVU, 0, kIwdgUpdateUs);
    IWDG->KR = IWDG_KR_RELOAD;  // with the new reload, and write-protects PR/RLR again
}

void watchdog_kick() { IWDG->KR = IWDG_KR_RELOAD; }

board::FlashDevice& storage() { return g_flash; }

uint32_t unique_id() {
    const volatile uint32_t* uid = reinterpret_cast<const volatile uint32_t*>(UID_BASE);
    return uid[0] ^ uid[1] ^ uid[2];
}

uint32_t cycles() { return DWT->CYCCNT; }

// Only the PIL board has a use for these two.
void report(const TickReport& /*r*/) {}
void booted(bool /*configured*/, uint8_t /*mount_status*/) {}

uint32_t stack_used_bytes() {
    const uintptr_t top = reinterpret_cast<uintptr_t>(&_estack);
    uintptr_t p = reinterpret_cast<uintptr_t>(&_sstack);
    while (p < top && *word_at(p) == kStackFill) p += sizeof(uint32_t);
    return static_cast<uint32_t>(top - p);
}

}  // namespace feeder::hal
