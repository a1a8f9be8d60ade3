/**
 * @file test_ddtrack_can.c
 * @brief The C pack / unpack and E2E code against the Python encoder's golden vectors.
 *
 *   gcc -std=c99 -Wall -Wextra -Werror -I. ddtrack_can.c ddtrack_e2e.c test_ddtrack_can.c -lm
 *
 * Prints one line per failure and a summary; exit status 0 only if all pass.
 */
#include <stdio.h>
#include <string.h>

#include "ddtrack_can.h"
#include "ddtrack_can_golden.h"
#include "ddtrack_e2e.h"

static int failures;
static int checks;

static void check(int ok, const char *what, int index)
{
    checks++;
    if (!ok) {
        failures++;
        printf("FAIL %s (vector %d)\n", what, index);
    }
}

static int same_double(double a, double b)
{
    return (a == b) || (a != a && b != b);
}

static void test_crc_check_value(void)
{
    /* AUTOSAR SWS CRC: CRC-8 SAE J1850 of "123456789" is 0x4B. */
    const uint8_t text[9] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
    const uint8_t part1[4] = {'1', '2', '3', '4'};
    const uint8_t part2[5] = {'5', '6', '7', '8', '9'};
    uint8_t chained = ddtrack_crc8_sae_j1850(part1, 4u, 0xFFu, true);

    chained = ddtrack_crc8_sae_j1850(part2, 5u, chained, false);
    check(ddtrack_crc8_sae_j1850(text, 9u, 0xFFu, true) == 0x4Bu, "CRC-8 check value", -1);
    check(chained == 0x4Bu, "CRC-8 chained check value", -1);
}

static void test_vectors(void)
{
    size_t i;
    int s;

    for (i = 0; i < GOLDEN_N_VECTORS; i++) {
        const struct golden_vector *v = &golden_vectors[i];
        uint8_t out[8];
        double phys[GOLDEN_MAX_SIGNALS];
        uint32_t sat = 0u;
        int n = golden_messages[v->msg].n_signals;

        memset(out, 0xA5, sizeof out);
        check(golden_messages[v->msg].encode(v->phys, v->counter, out, &sat) == 0, "pack returns 8", (int)i);
        check(memcmp(out, v->bytes, 8u) == 0, "pack + protect bytes equal the Python encoder's", (int)i);
        check(sat == v->sat, "saturation count", (int)i);
        check(golden_messages[v->msg].decode(v->bytes, phys) == 0, "unpack", (int)i);
        for (s = 0; s < n; s++) {
            check(same_double(phys[s], v->decoded[s]), "decoded value equals Python's (exact)", (int)i);
        }
    }
}

static void test_rx_sequence(void)
{
    ddtrack_e2e_channel_t ch;
    size_t i;

    check(ddtrack_e2e_channel_init(&ch, GOLDEN_SEQ_DATA_ID, GOLDEN_SEQ_LENGTH, GOLDEN_SEQ_MAX_DELTA) == 0,
          "channel init", -1);
    check(ddtrack_e2e_channel_init(&ch, GOLDEN_SEQ_DATA_ID, GOLDEN_SEQ_LENGTH, 15u) != 0,
          "channel init refuses max_delta 15", -1);
    (void)ddtrack_e2e_channel_init(&ch, GOLDEN_SEQ_DATA_ID, GOLDEN_SEQ_LENGTH, GOLDEN_SEQ_MAX_DELTA);
    for (i = 0; i < GOLDEN_N_RX; i++) {
        int got = (int)ddtrack_e2e_check(&ch, golden_rx_sequence[i].data, golden_rx_sequence[i].len);
        check(got == golden_rx_sequence[i].expected, "receiver class equals Python's", (int)i);
    }
}

int main(void)
{
    test_crc_check_value();
    test_vectors();
    test_rx_sequence();
    printf("golden: %u vectors, %u receiver frames, %d checks, %d failures\n", (unsigned)GOLDEN_N_VECTORS,
           (unsigned)GOLDEN_N_RX, checks, failures);
    return failures == 0 ? 0 : 1;
}
