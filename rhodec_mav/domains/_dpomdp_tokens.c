/* The conversion of one token of a .dpomdp file to its float (for the kernels of
 * _dpomdp_kernels.c: number_lines, split_rows).
 *
 * A token's value is float(token) bit for bit: m · 10^e in one IEEE operation (m · 10^e or
 * m / 10^-e) when its significant digits m <= 2^53 and |e| <= 22 (both operands exact, so
 * the one rounding is the correct one: Clinger's fast path; only where doubles are evaluated
 * in double precision, FLT_EVAL_METHOD 0), else PyOS_string_to_double, the function float()
 * itself uses. Tokens off the fast path are cached by their text.
 */
#include <float.h>

#include "_dpomdp_tokens.h"

#define SLOTS 4096 /* the cache of tokens off the fast path (a power of 2) */
#define PROBES 8

/* A token converted by PyOS_string_to_double and its value (len 0: free). The cache only
 * saves time: a value is a function of the token's text, and the GIL is held throughout. */
struct slot {
    char text[MAX_TOKEN];
    Py_ssize_t len;
    double value;
};
static struct slot cache[SLOTS];

static const double POW10[23] = {
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11,
    1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

/* The cache's slot of the token t[0 : n]: the one holding it (*found = 1), else the free
 * slot it would take (NULL when its probes are all taken, *found = 0). */
static inline struct slot *
cache_slot(const char *t, Py_ssize_t n, int *found)
{
    uint64_t h = token_hash(t, n);
    *found = 0;
    for (uint64_t probe = 0; probe < PROBES; probe++) {
        struct slot *c = &cache[(h + probe) & (SLOTS - 1)];
        if (c->len == n && memcmp(c->text, t, (size_t)n) == 0) {
            *found = 1;
            return c;
        }
        if (c->len == 0)
            return c;
    }
    return NULL;
}

/* The value of the token t[0 : n] into *out; 0 when it is not a number by float(). */
int
dpomdp_token_value(const char *t, Py_ssize_t n, double *out)
{
    Py_ssize_t i = 0;
    int negative = 0;
    if (n > MAX_TOKEN)
        return 0;
    if (n > 16) {  /* long: likely off the fast path, so maybe in the cache (valid there) */
        int found;
        struct slot *c = cache_slot(t, n, &found);
        if (found) {
            *out = c->value;
            return 1;
        }
    }
    if (t[i] == '+' || t[i] == '-') {
        negative = t[i] == '-';
        i++;
    }
    uint64_t m = 0;
    int digits = 0;         /* significant digits in m */
    int exact = 1;          /* m holds every significant digit */
    long e10 = 0;
    int seen = 0;           /* digits before or after the point */
    while (i < n && t[i] >= '0' && t[i] <= '9') {
        seen = 1;
        if (m == 0 && t[i] == '0') {
            i++;
            continue;
        }
        if (digits < 19) {
            m = 10 * m + (uint64_t)(t[i] - '0');
            digits++;
        } else {
            exact = 0;
        }
        i++;
    }
    if (i < n && t[i] == '.') {
        i++;
        while (i < n && t[i] >= '0' && t[i] <= '9') {
            seen = 1;
            if (m == 0 && t[i] == '0') {
                e10--;
                i++;
                continue;
            }
            if (digits < 19) {
                m = 10 * m + (uint64_t)(t[i] - '0');
                digits++;
                e10--;
            } else {
                exact = 0;
            }
            i++;
        }
    }
    if (!seen)
        return 0;
    if (i < n && (t[i] == 'e' || t[i] == 'E')) {
        i++;
        int eneg = 0;
        if (i < n && (t[i] == '+' || t[i] == '-')) {
            eneg = t[i] == '-';
            i++;
        }
        if (i >= n)
            return 0;
        long ev = 0;
        while (i < n && t[i] >= '0' && t[i] <= '9') {
            if (ev < 100000)
                ev = 10 * ev + (t[i] - '0');
            i++;
        }
        e10 += eneg ? -ev : ev;
    }
    if (i != n)
        return 0;
#if defined(FLT_EVAL_METHOD) && FLT_EVAL_METHOD == 0
    if (exact && m <= ((uint64_t)1 << 53) && e10 >= -22 && e10 <= 22) {
        double v = (double)m;
        v = e10 < 0 ? v / POW10[-e10] : v * POW10[e10];
        *out = negative ? -v : v;
        return 1;
    }
#endif
    /* the grammar holds: the token seen before (the cache), else float()'s own
     * conversion of a NUL-terminated copy */
    int found;
    struct slot *free_slot = cache_slot(t, n, &found);
    if (found) {
        *out = free_slot->value;
        return 1;
    }
    char copy[MAX_TOKEN + 1];
    memcpy(copy, t, (size_t)n);
    copy[n] = '\0';
    char *end = NULL;
    double v = PyOS_string_to_double(copy, &end, NULL);
    if (v == -1.0 && PyErr_Occurred()) {
        PyErr_Clear();
        return 0;
    }
    if (end != copy + n)
        return 0;
    if (free_slot != NULL) {
        memcpy(free_slot->text, t, (size_t)n);
        free_slot->len = n;
        free_slot->value = v;
    }
    *out = v;
    return 1;
}
