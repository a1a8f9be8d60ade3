/* main.c: a minimal Cortex-M4 application around the ddtrack firmware (docs/c_export.md, "Porting to
 * your MCU"). Bare metal, no vendor HAL: SysTick fires every 10 ms and its handler runs one control
 * period; the CAN receive path (here a function the CAN driver's RX interrupt would call) unpacks
 * the plant's frames with the generated ddtrack_can.c and turns the raw signals into the firmware's
 * Q formats with integer arithmetic. Builds with arm-none-eabi-gcc (tests/test_c_mcu.py):
 *
 *   arm-none-eabi-gcc -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16 -std=c99 -Os \
 *     -I../../include -I../../generated -I../../can -ffunction-sections -fdata-sections \
 *     -nostartfiles -Wl,--gc-sections -T cortex_m4.ld --specs=nano.specs \
 *     main.c ../../src/ddt_*.c ../../can/ddtrack_can.c ../../can/ddtrack_e2e.c -o app.elf
 */
#include <stdint.h>

#include "ddtrack.h"
#include "ddtrack_can.h"
#include "ddtrack_can_scale.h"
#include "ddtrack_e2e.h"
#include "ddtrack_fixed_params.h"

#define CORE_HZ UINT32_C(16000000) /* the core clock after reset on many parts; set yours */
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)

static ddt_tracker_t tracker;         /* all controller state: caller-owned, static */
static volatile ddt_meas_q_t meas;    /* the latest measurement, written by the CAN RX path */
static ddt_pose_q_t zd[2];            /* desired poses Z_d(k), Z_d(k+1): your trajectory source */
static volatile int32_t motor_cmd[2]; /* the voltages for the PWM driver, volt format */
static uint32_t tx_saturations;       /* voltages clamped to the CAN signal range */

/* CAN raw <-> Q formats, integer only, with the generated constants of ddtrack_can_scale.h:
 * Nearest(x mul 2^shift / div) in exact int64 arithmetic (hil/can/cexport.py proves each: for
 * speeds and currents it equals the Python float path for every raw value). */
static int32_t speed_q(int16_t raw)
{
    return (int32_t)ddtrack_can_scale(raw, DDTRACK_CAN_WHEEL_SPEED_TO_Q_MUL, DDTRACK_CAN_WHEEL_SPEED_TO_Q_SHIFT,
                                      DDTRACK_CAN_WHEEL_SPEED_TO_Q_DIV);
}

static int32_t current_q(int16_t raw)
{
    return (int32_t)ddtrack_can_scale(raw, DDTRACK_CAN_CURRENT_TO_Q_MUL, DDTRACK_CAN_CURRENT_TO_Q_SHIFT,
                                      DDTRACK_CAN_CURRENT_TO_Q_DIV);
}

static int16_t voltage_raw(int32_t q, uint32_t *sat)
{
    return (int16_t)ddtrack_can_scale_sat(q, DDTRACK_CAN_VOLTAGE_FROM_Q_MUL, DDTRACK_CAN_VOLTAGE_FROM_Q_SHIFT,
                                          DDTRACK_CAN_VOLTAGE_FROM_Q_DIV, DDTRACK_CAN_VOLTAGE_RAW_MIN,
                                          DDTRACK_CAN_VOLTAGE_RAW_MAX, sat);
}

/* Called by the CAN driver for each received frame (check CRC / alive counter with ddtrack_e2e first). */
void can_rx(uint32_t id, const uint8_t *data, uint8_t len);
void can_rx(uint32_t id, const uint8_t *data, uint8_t len)
{
    if (id == DDTRACK_CAN_PLANT_WHEEL_SPEED_FRAME_ID) {
        struct ddtrack_can_plant_wheel_speed_t f;
        if (ddtrack_can_plant_wheel_speed_unpack(&f, data, len) == 0) {
            meas.w_r = speed_q(f.wheel_speed_r);
            meas.w_l = speed_q(f.wheel_speed_l);
        }
    } else if (id == DDTRACK_CAN_PLANT_MOTOR_CURRENT_FRAME_ID) {
        struct ddtrack_can_plant_motor_current_t f;
        if (ddtrack_can_plant_motor_current_unpack(&f, data, len) == 0) {
            meas.i_r = current_q(f.current_r);
            meas.i_l = current_q(f.current_l);
        }
    } else {
        /* other frames: not for the controller */
    }
}

/* The CAN controller's receive interrupt (IRQ 0 here; your part's vector and mailbox registers
 * differ): read the frame out of the mailbox, hand it to can_rx. */
static volatile uint32_t rx_id;
static volatile uint8_t rx_data[8];
void CAN_RX_IRQHandler(void);
void CAN_RX_IRQHandler(void)
{
    uint8_t d[8];
    uint8_t i;
    for (i = 0u; i < 8u; ++i) {
        d[i] = rx_data[i]; /* from the mailbox */
    }
    can_rx(rx_id, d, 8u);
}

/* One control period (10 ms). */
void SysTick_Handler(void);
void SysTick_Handler(void)
{
    ddt_meas_q_t m;
    const ddt_volt_q_t *u;
    struct ddtrack_can_ctrl_motor_voltage_t tx;
    uint8_t frame[8];
    m.w_r = meas.w_r; /* a copy: the RX interrupt may update meas meanwhile */
    m.w_l = meas.w_l;
    m.i_r = meas.i_r;
    m.i_l = meas.i_l;
    u = ddt_tracker_step(&tracker, &m, 0, &zd[0], &zd[1]);
    motor_cmd[0] = u->v_r;
    motor_cmd[1] = u->v_l;
    (void)ddtrack_can_ctrl_motor_voltage_init(&tx);
    tx.voltage_r = voltage_raw(u->v_r, &tx_saturations);
    tx.voltage_l = voltage_raw(u->v_l, &tx_saturations);
    tx.cmd_status = u->status;
    (void)ddtrack_can_ctrl_motor_voltage_pack(frame, &tx, sizeof frame); /* then CRC, counter, send */
    /* advance zd[] to the next desired poses here */
}

int main(void);
int main(void)
{
    ddt_tracker_init(&tracker, DDT_CTL_LQR, 0, DDT_ESTIMATOR_ODOMETRY);
    SYST_RVR = CORE_HZ / 100u - 1u; /* 10 ms */
    SYST_CVR = 0u;
    SYST_CSR = 7u; /* core clock, interrupt, enable */
    for (;;) {
        __asm volatile("wfi");
    }
}

/* Start-up: the stack top and the vector table (no C library start files: .data/.bss set up here). */
extern uint32_t _estack, _sidata, _sdata, _edata, _sbss, _ebss;
void Reset_Handler(void);
void Default_Handler(void);
void Reset_Handler(void)
{
    uint32_t *src = &_sidata;
    uint32_t *dst = &_sdata;
    while (dst < &_edata) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss; ++dst) {
        *dst = 0u;
    }
    (void)main();
    for (;;) {
    }
}

void Default_Handler(void)
{
    for (;;) {
    }
}

typedef void (*vector_t)(void);
__attribute__((section(".isr_vector"), used)) static const vector_t vectors[17] = {
    (vector_t)(uintptr_t)&_estack, Reset_Handler, Default_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, 0, 0, 0, 0, Default_Handler, Default_Handler, 0, Default_Handler,
    SysTick_Handler, CAN_RX_IRQHandler,
};
