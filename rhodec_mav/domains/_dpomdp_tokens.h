/* Shared by the compiled kernels of the .dpomdp reader (_dpomdp_kernels.c) and their
 * token conversion (_dpomdp_tokens.c): word(p), the 8 bytes of a text from p as a
 * little-endian uint64 (blanks past its end), a mask of a word's low k bytes, a hash of a
 * short text, and the conversion of one token.
 */
#ifndef RHODEC_DPOMDP_TOKENS_H
#define RHODEC_DPOMDP_TOKENS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define MAX_TOKEN 64 /* bytes of a token at most */

static inline uint64_t
word_at(const unsigned char *d, Py_ssize_t len, int64_t p)
{
    uint64_t w = 0;
    if (p >= 0 && p + 8 <= len) {
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
        memcpy(&w, d + p, 8);
        return w;
#endif
    }
    for (int i = 0; i < 8; i++) {
        int64_t q = p + i;
        uint64_t b = (q >= 0 && q < len) ? d[q] : ' ';
        w |= b << (8 * i);
    }
    return w;
}

static inline uint64_t
low_bytes(int64_t k)
{
    return k >= 8 ? ~(uint64_t)0 : k <= 0 ? 0 : (((uint64_t)1 << (8 * k)) - 1);
}

/* The cache's hash of a token: its 8-byte words (the last one masked), multiplied in. */
static inline uint64_t
token_hash(const char *t, Py_ssize_t n)
{
    uint64_t h = (uint64_t)n * 0x9E3779B97F4A7C15ULL;
    Py_ssize_t j = 0;
    for (; j + 8 <= n; j += 8) {
        uint64_t w;
        memcpy(&w, t + j, 8);
        h = (h ^ w) * 0xBF58476D1CE4E5B9ULL;
        h ^= h >> 31;
    }
    if (j < n) {
        uint64_t w = 0;
        memcpy(&w, t + j, (size_t)(n - j));
        h = (h ^ w) * 0x94D049BB133111EBULL;
        h ^= h >> 29;
    }
    return h;
}

/* The value of the token t[0 : n] into *out: 1 when it is a number by float() (its value
 * bit for bit), else 0 (_dpomdp_tokens.c). */
int dpomdp_token_value(const char *t, Py_ssize_t n, double *out);

#endif
