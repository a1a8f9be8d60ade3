/* sat_paths.c: the saturating helpers of ddt_fixed.h as plain functions, for the test that runs
 * the Cortex-M4 build (QADD / QSUB through ACLE) and the portable build (-DDDT_PORTABLE) on the
 * same inputs in an emulator (tests/test_c_mcu.py). Not firmware. */
#include "ddt_fixed.h"

int32_t sat_add(int32_t a, int32_t b);
int32_t sat_sub(int32_t a, int32_t b);
int32_t sat_narrow(int32_t lo, int32_t hi);

int32_t sat_add(int32_t a, int32_t b) { return ddt_add_sat(a, b); }
int32_t sat_sub(int32_t a, int32_t b) { return ddt_sub_sat(a, b); }
/* sat32 of the int64 (hi << 32) + (uint32) lo: the 64-bit argument split in two registers. */
int32_t sat_narrow(int32_t lo, int32_t hi)
{
    return ddt_sat32((int64_t)(((uint64_t)(uint32_t)hi << 32) | (uint32_t)lo));
}

void _start(void);
void _start(void) {}
