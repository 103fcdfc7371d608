/* Python's random.Random, draw for draw: MT19937 (CPython's _randommodule.c)
 * and the few formulas of Lib/random.py (3.11) the controllers call over it.
 * A robot's stream is imported from its random.Random with getstate() and
 * exported back with setstate(), so the Python and C paths share one stream. */
#ifndef SUBCDM_MT_H
#define SUBCDM_MT_H

#include <math.h>
#include <stdint.h>

#define MT_N 624
#define MT_M 397

typedef struct {
    uint32_t state[MT_N];
    int index;
} MT;

static inline uint32_t mt_next(MT *mt) {
    static const uint32_t mag01[2] = {0x0U, 0x9908b0dfU};
    uint32_t y;
    uint32_t *s = mt->state;
    if (mt->index >= MT_N) {
        int kk;
        for (kk = 0; kk < MT_N - MT_M; kk++) {
            y = (s[kk] & 0x80000000U) | (s[kk + 1] & 0x7fffffffU);
            s[kk] = s[kk + MT_M] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        for (; kk < MT_N - 1; kk++) {
            y = (s[kk] & 0x80000000U) | (s[kk + 1] & 0x7fffffffU);
            s[kk] = s[kk + (MT_M - MT_N)] ^ (y >> 1) ^ mag01[y & 0x1U];
        }
        y = (s[MT_N - 1] & 0x80000000U) | (s[0] & 0x7fffffffU);
        s[MT_N - 1] = s[MT_M - 1] ^ (y >> 1) ^ mag01[y & 0x1U];
        mt->index = 0;
    }
    y = s[mt->index++];
    y ^= (y >> 11);
    y ^= (y << 7) & 0x9d2c5680U;
    y ^= (y << 15) & 0xefc60000U;
    y ^= (y >> 18);
    return y;
}

/* random.random(): 53 bits from two words (genrand_res53) */
static inline double mt_random(MT *mt) {
    uint32_t a = mt_next(mt) >> 5, b = mt_next(mt) >> 6;
    return ((double)a * 67108864.0 + (double)b) * (1.0 / 9007199254740992.0);
}

/* random.getrandbits(k) for 1 <= k <= 32 */
static inline uint32_t mt_bits(MT *mt, int k) { return mt_next(mt) >> (32 - k); }

/* random.randrange(n), n >= 1: _randbelow_with_getrandbits */
static inline long mt_below(MT *mt, long n) {
    int k = 0;
    for (unsigned long v = (unsigned long)n; v; v >>= 1) k++;   /* n.bit_length() */
    uint32_t r = mt_bits(mt, k);
    while ((long)r >= n) r = mt_bits(mt, k);
    return (long)r;
}

/* random.uniform(a, b) */
static inline double mt_uniform(MT *mt, double a, double b) { return a + (b - a) * mt_random(mt); }

/* random.expovariate(lambd): -log(1.0 - random()) / lambd */
static inline double mt_expovariate(MT *mt, double lambd) { return -log(1.0 - mt_random(mt)) / lambd; }

/* Python's round(x) to an int: half to even, as nearbyint in the default mode */
static inline long py_round(double x) { return (long)nearbyint(x); }

/* agent/controllers/walk.py exp_ticks: an Exp(mean) duration in whole ticks, >= 1 */
static inline long exp_ticks(MT *mt, double mean_ticks) {
    if (mean_ticks <= 0) return 1;
    long t = py_round(mt_expovariate(mt, 1.0 / mean_ticks));
    return t < 1 ? 1 : t;
}

#endif
