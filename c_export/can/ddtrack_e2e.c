/**
 * @file ddtrack_e2e.c
 * @brief E2E profile 11 protect / check and saturating conversion; see ddtrack_e2e.h.
 */
#include "ddtrack_e2e.h"


#ifndef EINVAL
#define EINVAL 22
#endif

static uint8_t crc8_step(uint8_t crc, uint8_t byte)
{
    uint8_t c = (uint8_t)(crc ^ byte);
    int bit;

    for (bit = 0; bit < 8; bit++) {
        c = (c & 0x80u) ? (uint8_t)((uint8_t)(c << 1) ^ 0x1Du) : (uint8_t)(c << 1);
    }
    return c;
}

uint8_t ddtrack_crc8_sae_j1850(const uint8_t *data, size_t len, uint8_t start, bool first)
{
    uint8_t crc = first ? 0xFFu : (uint8_t)(start ^ 0xFFu);
    size_t i;

    for (i = 0; i < len; i++) {
        crc = crc8_step(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t ddtrack_e2e_crc(const uint8_t *frame, size_t len, uint16_t data_id)
{
    uint8_t id_lo = (uint8_t)(data_id & 0xFFu);
    uint8_t id_hi = (uint8_t)((data_id >> 8) & 0xFFu);
    uint8_t crc;

    crc = ddtrack_crc8_sae_j1850(&id_lo, 1u, 0xFFu, false);
    crc = ddtrack_crc8_sae_j1850(&id_hi, 1u, crc, false);
    crc = ddtrack_crc8_sae_j1850(&frame[1], len - 1u, crc, false);
    return (uint8_t)(crc ^ 0xFFu);
}

void ddtrack_e2e_protect(uint8_t *frame, size_t len, uint16_t data_id, uint8_t counter)
{
    frame[1] = (uint8_t)((frame[1] & 0xF0u) | (uint8_t)(counter % DDTRACK_E2E_COUNTER_MODULO));
    frame[0] = ddtrack_e2e_crc(frame, len, data_id);
}

int ddtrack_e2e_channel_init(ddtrack_e2e_channel_t *ch, uint16_t data_id, uint8_t length, uint8_t max_delta)
{
    int i;

    if (max_delta < 1u || max_delta >= DDTRACK_E2E_COUNTER_MODULO) {
        return -EINVAL;
    }
    ch->data_id = data_id;
    ch->length = length;
    ch->max_delta = max_delta;
    ch->last_counter = 0u;
    ch->synced = false;
    ch->lost = 0u;
    for (i = 0; i < (int)DDTRACK_RX_NCLASSES; i++) {
        ch->counts[i] = 0u;
    }
    return 0;
}

static ddtrack_rx_class_t classify(ddtrack_e2e_channel_t *ch, const uint8_t *data, size_t len)
{
    uint8_t counter;
    uint8_t delta;
    bool was_synced;
    uint8_t last;

    if (len != ch->length) {
        return DDTRACK_RX_WRONG_DLC;
    }
    if (ddtrack_e2e_crc(data, len, ch->data_id) != data[0]) {
        return DDTRACK_RX_BAD_CRC;
    }
    counter = (uint8_t)(data[1] & 0x0Fu);
    if (counter >= DDTRACK_E2E_COUNTER_MODULO) {
        return DDTRACK_RX_WRONG_SEQUENCE;
    }
    was_synced = ch->synced;
    last = ch->last_counter;
    ch->last_counter = counter; /* resynchronise on every frame with a valid CRC */
    ch->synced = true;
    if (!was_synced) {
        return DDTRACK_RX_OK;
    }
    delta = (uint8_t)((counter + DDTRACK_E2E_COUNTER_MODULO - last) % DDTRACK_E2E_COUNTER_MODULO);
    if (delta == 0u) {
        return DDTRACK_RX_REPEATED;
    }
    if (delta == 1u) {
        return DDTRACK_RX_OK;
    }
    if (delta <= ch->max_delta) {
        ch->lost += (uint32_t)(delta - 1u);
        return DDTRACK_RX_SOME_LOST;
    }
    return DDTRACK_RX_WRONG_SEQUENCE;
}

ddtrack_rx_class_t ddtrack_e2e_check(ddtrack_e2e_channel_t *ch, const uint8_t *data, size_t len)
{
    ddtrack_rx_class_t cls = classify(ch, data, len);

    ch->counts[cls]++;
    return cls;
}

int64_t ddtrack_can_scale(int64_t x, int32_t mul, int shift, int64_t div)
{
    int64_t t = x * mul;
    int64_t b = t / div; /* C truncates toward zero: make it floor */
    int64_t c = t % div;
    int64_t p = (int64_t)1 << shift;

    if (c < 0) {
        c += div;
        b -= 1;
    }
    return b * p + (c * p + div / 2) / div; /* c >= 0: / is floor; floor(n / d + 1/2) = (n + floor(d/2)) / d */
}

int32_t ddtrack_can_scale_sat(int64_t x, int32_t mul, int shift, int64_t div, int32_t lo, int32_t hi, uint32_t *sat)
{
    int64_t v = ddtrack_can_scale(x, mul, shift, div);

    if (v > hi || v < lo) {
        if (sat != NULL) {
            (*sat)++;
        }
        return (v > hi) ? hi : lo;
    }
    return (int32_t)v;
}
