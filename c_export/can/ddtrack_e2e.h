/**
 * @file ddtrack_e2e.h
 * @brief AUTOSAR E2E profile 11 (both Data ID bytes) for the ddtrack HIL frames,
 *        and the sender-side saturating signal conversion.
 *
 * Mirrors hil/can/e2e.py and hil/can/codec.py operation for operation:
 * byte 0 = CRC-8 SAE J1850 (poly 0x1D) over Data ID low, Data ID high and
 * bytes 1..len-1; low nibble of byte 1 = alive counter 0..14.
 * No heap, no global state; all state lives in caller-owned structs.
 */
#ifndef DDTRACK_E2E_H
#define DDTRACK_E2E_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define DDTRACK_E2E_COUNTER_MODULO (15u)

/** Receiver classification of one frame (hil/can/e2e.py RxClass, same values). */
typedef enum {
    DDTRACK_RX_OK = 0,             /**< next counter, or the first valid frame */
    DDTRACK_RX_REPEATED = 1,       /**< same counter again: no new data */
    DDTRACK_RX_SOME_LOST = 2,      /**< gap of 2..max_delta: data usable */
    DDTRACK_RX_WRONG_SEQUENCE = 3, /**< gap above max_delta, or counter 15 */
    DDTRACK_RX_BAD_CRC = 4,
    DDTRACK_RX_WRONG_DLC = 5,
    DDTRACK_RX_UNKNOWN_ID = 6,     /**< assigned by the dispatcher, never by a channel */
    DDTRACK_RX_NCLASSES = 7
} ddtrack_rx_class_t;

/** Receiver state for one Data ID. */
typedef struct {
    uint16_t data_id;
    uint8_t length;
    uint8_t max_delta;
    uint8_t last_counter;
    bool synced;          /**< false until the first frame with a valid CRC */
    uint32_t lost;        /**< frames known lost from counter gaps */
    uint32_t counts[DDTRACK_RX_NCLASSES];
} ddtrack_e2e_channel_t;

/** AUTOSAR Crc_CalculateCRC8: init 0xFF, final XOR 0xFF; chains when first is false. */
uint8_t ddtrack_crc8_sae_j1850(const uint8_t *data, size_t len, uint8_t start, bool first);

/** CRC byte of a frame (bytes 1..len-1 and the Data ID). len >= 2. */
uint8_t ddtrack_e2e_crc(const uint8_t *frame, size_t len, uint16_t data_id);

/** Write counter (mod 15) into the low nibble of byte 1, then the CRC into byte 0. */
void ddtrack_e2e_protect(uint8_t *frame, size_t len, uint16_t data_id, uint8_t counter);

/** Returns 0, or -EINVAL for max_delta outside 1..14. */
int ddtrack_e2e_channel_init(ddtrack_e2e_channel_t *ch, uint16_t data_id, uint8_t length, uint8_t max_delta);

/** Classify one received frame and count it. Never fails; data may be any length. */
ddtrack_rx_class_t ddtrack_e2e_check(ddtrack_e2e_channel_t *ch, const uint8_t *data, size_t len);

/**
 * Integer scaling between the firmware's Q formats and raw CAN signal values (no floating point):
 * Nearest(x * mul * 2^shift / div), rounding to nearest with ties toward +inf (the firmware's rule),
 * computed exactly: x * mul = div * b + c with 0 <= c < div, result b * 2^shift + Nearest(c 2^shift / div).
 * Preconditions (the constants of ddtrack_can_scale.h meet them): div > 0, |x * mul| and
 * |b| 2^shift fit int64, c 2^shift + div fits int64.
 */
int64_t ddtrack_can_scale(int64_t x, int32_t mul, int shift, int64_t div);

/** ddtrack_can_scale, saturated to [lo, hi]; a clamp increments *sat (if not NULL). */
int32_t ddtrack_can_scale_sat(int64_t x, int32_t mul, int shift, int64_t div, int32_t lo, int32_t hi, uint32_t *sat);

#ifdef __cplusplus
}
#endif

#endif /* DDTRACK_E2E_H */
