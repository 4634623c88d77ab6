/* The compiled kernels of the .dpomdp reader (optional: setup.py builds them where a C
 * compiler is found; without them the reader's numpy paths give the same answers).
 *
 * number_lines(data, starts, ends, rows) -> (values, counts, valid): the lines of numbers
 * of a text converted in one pass (rhodec_mav/domains/dpomdp_numbers.py,
 * CompiledNumberLines):
 *   data    bytes-like: the text
 *   starts, ends  int64 buffers: line r holds data[starts[r] : ends[r]]
 *   rows    int64 buffer: the lines to convert (their order is the order of values)
 *   values  bytearray: float64 of the tokens of the valid rows, row after row
 *   counts  bytearray: int64 per row, its number of tokens (0 when the row is not valid)
 *   valid   bytearray: uint8 per row, 1 when every byte is a blank (space, tab) or one of
 *           "0123456789eE+-." and every blank-separated token is a number by Python's
 *           float() (its grammar restricted to those bytes), each at most MAX_TOKEN bytes.
 *
 * A token's value is float(token) bit for bit (_dpomdp_tokens.c: Clinger's fast path,
 * else CPython's PyOS_string_to_double). A token of at most 8 bytes equal to the token
 * before it takes its value.
 * A row of at least SAME_ROW bytes whose text equals an earlier row's (matrix files repeat
 * their rows: a deterministic transition is zeros and one 1.0) takes that row's verdict and
 * numbers by one copy; rows are hashed by line_hash and compared whole (memcmp).
 *
 * word_codes(keys) -> (codes, rep): the distinct values of a uint64 buffer
 * (rhodec_mav/domains/dpomdp_keys.py, _hashed_codes): codes[i] = c where keys[i] is the c-th
 * distinct key in order of first appearance, rep[c] = its first position (int64 bytearrays).
 * An open-addressing table of the distinct keys, doubled at half load: exact (keys compared
 * whole), one multiply and a probe or two per key.
 *
 * match_rows(data, st, vst, vlen, hit, masks, pats, offsets, widths) -> (m, keys, vkey): one
 * line template checked on every line (rhodec_mav/domains/dpomdp_fastscan.py, _match).
 * Line i starts at st[i], its value at vst[i] with vlen[i] bytes (vlen of length 1: one for
 * all); word(p) is the 8 bytes of the text from p as a little-endian uint64, blanks past its
 * end. Line i passes when hit[i] and (word(st[i] + 8k) & masks[k]) == pats[k] for every k;
 * hit (a writable uint8 buffer) is cleared where it does not. For the m lines that pass, in
 * order: keys[f * n + j] = word(st + offsets[f]) & low(widths[f] bytes) and
 * vkey[j] = word(vst) & low(min(vlen, 8) bytes) (uint64 bytearrays; n = len(st)).
 *
 * split_rows(data, starts, ends, rows, colons, row_form) -> (m, hit, keys, vst, ven, vkey,
 *                                                            values, good):
 * the entry lines rows (each starting "T:", "O:" or "R:") split at their ':' in one pass,
 * whatever their fields' widths (rhodec_mav/domains/dpomdp_split.py, split_group). Line r
 * is data[starts[r] : ends[r]]. It *splits* when it has exactly `colons` ':' bytes, the
 * first at its offset 1, and no '#'; each of its F = colons - 1 fields (the text between
 * two ':', trimmed of blanks: space, tab) has 1..8 bytes; its value (the text after the
 * last ':', trimmed) has 1..MAX_VALUE bytes, or 0 when row_form. hit (uint8 per row) is 1
 * where row i splits; for the m rows that do, in order (j-th of them):
 * keys[f * n + j] = word(field f's start) & low(its length) (so one key per field text, as
 * match_rows), vst[j] / ven[j] = the value's start / end and vkey[j] = word(vst) &
 * low(min(its length, 8)) (bytearrays: int64 / uint64; n = len(rows)); values[j] (float64)
 * and good[j] (uint8) as number_lines' on the value alone (good: one token of number bytes,
 * a number by float(), values[j] its value; else 0.0), both 0 in a row form. A value of at
 * most 8 bytes equal to one of the last ones (a table of 2^VALUE_BITS by key) takes its
 * value and verdict.
 *
 * newlines(data, lo, hi) -> ends or None: the positions of the newlines in data[lo:hi]
 * (an int64 bytearray), None if that piece holds a byte >= 128 or a control character other
 * than newline and tab (rhodec_mav/domains/dpomdp_runs.py, _window_ends).
 */
#include <stdlib.h>

#include "_dpomdp_tokens.h"

/* Whether line r of a text of len bytes (line r: [st[r], en[r])) exists and lies in it. */
static inline int
row_inside(int64_t r, Py_ssize_t n_lines, const int64_t *st, const int64_t *en, Py_ssize_t len)
{
    return r >= 0 && r < n_lines && st[r] >= 0 && en[r] <= len && st[r] <= en[r];
}

/* 0 blank, 1 number byte, 2 anything else (the row is not valid). */
static unsigned char CLASS[256];

#define SAME_ROW 32 /* rows of this many bytes or more are looked up among the earlier ones */

/* A row's hash: four independent lanes of 8-byte words (so the multiplies overlap), mixed
 * with the length at the end. Only equal hashes are compared, whole. */
static inline uint64_t
line_hash(const char *t, Py_ssize_t n)
{
    uint64_t h0 = 0x9E3779B97F4A7C15ULL, h1 = 0xBF58476D1CE4E5B9ULL;
    uint64_t h2 = 0x94D049BB133111EBULL, h3 = 0xD6E8FEB86659FD93ULL;
    Py_ssize_t j = 0;
    for (; j + 32 <= n; j += 32) {
        uint64_t w[4];
        memcpy(w, t + j, 32);
        h0 = (h0 ^ w[0]) * 0xFF51AFD7ED558CCDULL;
        h1 = (h1 ^ w[1]) * 0xC4CEB9FE1A85EC53ULL;
        h2 = (h2 ^ w[2]) * 0xFF51AFD7ED558CCDULL;
        h3 = (h3 ^ w[3]) * 0xC4CEB9FE1A85EC53ULL;
    }
    uint64_t h = (h0 ^ (h1 >> 29) ^ (h2 << 17) ^ (h3 >> 41)) + (uint64_t)n;
    return token_hash(t + j, n - j) ^ (h * 0x9E3779B97F4A7C15ULL);
}

static PyObject *
number_lines(PyObject *self, PyObject *args)
{
    Py_buffer data, starts, ends, rows;
    if (!PyArg_ParseTuple(args, "y*y*y*y*", &data, &starts, &ends, &rows))
        return NULL;
    PyObject *result = NULL, *values = NULL, *counts = NULL, *valid = NULL;
    const char *text = (const char *)data.buf;
    const int64_t *st = (const int64_t *)starts.buf, *en = (const int64_t *)ends.buf;
    const int64_t *rw = (const int64_t *)rows.buf;
    Py_ssize_t n_lines = starts.len / 8, n_rows = rows.len / 8;
    if (ends.len / 8 != n_lines) {
        PyErr_SetString(PyExc_ValueError, "starts and ends differ in length");
        goto done;
    }
    /* at most one token per two bytes of the rows */
    Py_ssize_t room = 0;
    for (Py_ssize_t k = 0; k < n_rows; k++) {
        int64_t r = rw[k];
        if (!row_inside(r, n_lines, st, en, data.len)) {
            PyErr_SetString(PyExc_IndexError, "a row outside the text");
            goto done;
        }
        room += (en[r] - st[r]) / 2 + 1;
    }
    values = PyByteArray_FromStringAndSize(NULL, room * 8);
    counts = PyByteArray_FromStringAndSize(NULL, n_rows * 8);
    valid = PyByteArray_FromStringAndSize(NULL, n_rows);
    if (values == NULL || counts == NULL || valid == NULL)
        goto done;
    double *out = (double *)PyByteArray_AS_STRING(values);
    int64_t *cnt = (int64_t *)PyByteArray_AS_STRING(counts);
    char *ok = PyByteArray_AS_STRING(valid);
    /* the earlier rows by their text: table[h] = 1 + k of the first row of a text (0:
     * free; 2^bits >= 2 n_rows slots), at[k] = the first of row k's values */
    int bits = 4;
    while (((Py_ssize_t)1 << bits) < 2 * n_rows)
        bits++;
    uint64_t mask = ((uint64_t)1 << bits) - 1;
    int64_t *table = calloc((size_t)1 << bits, sizeof(int64_t));
    Py_ssize_t *at = malloc((size_t)(n_rows + 1) * sizeof(Py_ssize_t));
    if (table == NULL || at == NULL) {
        free(table);
        free(at);
        PyErr_NoMemory();
        goto done;
    }
    Py_ssize_t used = 0, prev_len = 0;
    uint64_t prev_word = 0;
    double prev_value = 0.0;
    for (Py_ssize_t k = 0; k < n_rows; k++) {
        const char *p = text + st[rw[k]], *end = text + en[rw[k]];
        Py_ssize_t first = used, n_row = end - p;
        at[k] = first;
        if (n_row >= SAME_ROW) {
            uint64_t h = line_hash(p, n_row) & mask;
            int seen = 0;
            while (table[h]) {
                int64_t j = table[h] - 1;
                if (en[rw[j]] - st[rw[j]] == n_row
                        && memcmp(text + st[rw[j]], p, (size_t)n_row) == 0) {
                    memcpy(out + used, out + at[j], (size_t)cnt[j] * sizeof(double));
                    used += cnt[j];
                    cnt[k] = cnt[j];
                    ok[k] = ok[j];
                    seen = 1;
                    break;
                }
                h = (h + 1) & mask;
            }
            if (seen)
                continue;
            table[h] = k + 1;
        }
        int good = 1;
        while (p < end) {
            unsigned char c = CLASS[(unsigned char)*p];
            if (c == 0) {
                p++;
                continue;
            }
            const char *t = p;
            while (p < end && CLASS[(unsigned char)*p] == 1)
                p++;
            if (p < end && CLASS[(unsigned char)*p] == 2) {
                good = 0;
                break;
            }
            Py_ssize_t n_t = p - t;
            uint64_t w = 0;
            if (n_t <= 8) {  /* the previous short token again (the 0.0 of a sparse row) */
                w = word_at((const unsigned char *)text, data.len, t - text) & low_bytes(n_t);
                if (n_t == prev_len && w == prev_word) {
                    out[used++] = prev_value;
                    continue;
                }
            }
            if (dpomdp_token_value(t, n_t, out + used) != 1) {
                good = 0;
                break;
            }
            if (n_t <= 8) {
                prev_len = n_t;
                prev_word = w;
                prev_value = out[used];
            }
            used++;
        }
        if (!good)
            used = first;
        cnt[k] = used - first;
        ok[k] = (char)good;
    }
    free(table);
    free(at);
    if (PyByteArray_Resize(values, used * 8) < 0)
        goto done;
    result = Py_BuildValue("(OOO)", values, counts, valid);
done:
    Py_XDECREF(values);
    Py_XDECREF(counts);
    Py_XDECREF(valid);
    PyBuffer_Release(&data);
    PyBuffer_Release(&starts);
    PyBuffer_Release(&ends);
    PyBuffer_Release(&rows);
    return result;
}

/* A table of 2^bits slots: slot[k] = 1 + code of the key held there (0: empty). */
static int
grow(int64_t **slot, int *bits, const uint64_t *keys, const int64_t *rep, Py_ssize_t k)
{
    int nb = *bits + 1;
    int64_t *fresh = PyMem_Calloc((size_t)1 << nb, sizeof(int64_t));
    if (fresh == NULL)
        return -1;
    uint64_t mask = ((uint64_t)1 << nb) - 1;
    for (Py_ssize_t c = 0; c < k; c++) {
        uint64_t h = (keys[rep[c]] * 0x9E3779B97F4A7C15ULL) >> (64 - nb);
        while (fresh[h])
            h = (h + 1) & mask;
        fresh[h] = c + 1;
    }
    PyMem_Free(*slot);
    *slot = fresh;
    *bits = nb;
    return 0;
}

static PyObject *
word_codes(PyObject *self, PyObject *args)
{
    Py_buffer buf;
    if (!PyArg_ParseTuple(args, "y*", &buf))
        return NULL;
    PyObject *result = NULL, *codes = NULL, *reps = NULL;
    int64_t *slot = NULL, *rep = NULL;
    const uint64_t *keys = (const uint64_t *)buf.buf;
    Py_ssize_t n = buf.len / 8, k = 0;
    int bits = 5;
    codes = PyByteArray_FromStringAndSize(NULL, n * 8);
    rep = PyMem_Malloc((size_t)(n > 0 ? n : 1) * sizeof(int64_t));
    slot = PyMem_Calloc((size_t)1 << bits, sizeof(int64_t));
    if (codes == NULL || rep == NULL || slot == NULL) {
        if (!PyErr_Occurred())
            PyErr_NoMemory();
        goto done;
    }
    int64_t *out = (int64_t *)PyByteArray_AS_STRING(codes);
    for (Py_ssize_t i = 0; i < n; i++) {
        uint64_t key = keys[i];
        uint64_t mask = ((uint64_t)1 << bits) - 1;
        uint64_t h = (key * 0x9E3779B97F4A7C15ULL) >> (64 - bits);
        int64_t c;
        for (;;) {
            c = slot[h];
            if (c == 0 || keys[rep[c - 1]] == key)
                break;
            h = (h + 1) & mask;
        }
        if (c == 0) {  /* a new key */
            rep[k] = i;
            slot[h] = ++k;
            c = k;
            if (2 * k > ((Py_ssize_t)1 << bits) && grow(&slot, &bits, keys, rep, k) < 0) {
                PyErr_NoMemory();
                goto done;
            }
        }
        out[i] = c - 1;
    }
    reps = PyByteArray_FromStringAndSize((const char *)rep, k * 8);
    if (reps != NULL)
        result = Py_BuildValue("(OO)", codes, reps);
done:
    Py_XDECREF(codes);
    Py_XDECREF(reps);
    PyMem_Free(rep);
    PyMem_Free(slot);
    PyBuffer_Release(&buf);
    return result;
}

static PyObject *
match_rows(PyObject *self, PyObject *args)
{
    Py_buffer data, st, vst, vlen, hit, masks, pats, offs, widths;
    if (!PyArg_ParseTuple(args, "y*y*y*y*w*y*y*y*y*", &data, &st, &vst, &vlen, &hit, &masks,
                          &pats, &offs, &widths))
        return NULL;
    PyObject *result = NULL, *keys = NULL, *vkeys = NULL;
    Py_ssize_t n = st.len / 8, K = masks.len / 8, F = offs.len / 8, nl = vlen.len / 8;
    if (vst.len / 8 != n || hit.len != n || (nl != n && nl != 1) || pats.len / 8 != K
        || widths.len / 8 != F) {
        PyErr_SetString(PyExc_ValueError, "match_rows: buffers of different lengths");
        goto done;
    }
    keys = PyByteArray_FromStringAndSize(NULL, F * n * 8);
    vkeys = PyByteArray_FromStringAndSize(NULL, n * 8);
    if (keys == NULL || vkeys == NULL)
        goto done;
    const unsigned char *d = (const unsigned char *)data.buf;
    const int64_t *s = st.buf, *v = vst.buf, *vl = vlen.buf, *o = offs.buf, *wd = widths.buf;
    const uint64_t *mk = masks.buf, *pt = pats.buf;
    unsigned char *h = hit.buf;
    uint64_t *ko = (uint64_t *)PyByteArray_AS_STRING(keys);
    uint64_t *vo = (uint64_t *)PyByteArray_AS_STRING(vkeys);
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        if (!h[i])
            continue;
        int pass = 1;
        for (Py_ssize_t k = 0; k < K && pass; k++)
            if (mk[k] && (word_at(d, data.len, s[i] + 8 * k) & mk[k]) != pt[k])
                pass = 0;
        if (!pass) {
            h[i] = 0;
            continue;
        }
        for (Py_ssize_t f = 0; f < F; f++)
            ko[f * n + m] = word_at(d, data.len, s[i] + o[f]) & low_bytes(wd[f]);
        vo[m] = word_at(d, data.len, v[i]) & low_bytes(vl[nl == 1 ? 0 : i]);
        m++;
    }
    result = Py_BuildValue("(nOO)", m, keys, vkeys);
done:
    Py_XDECREF(keys);
    Py_XDECREF(vkeys);
    PyBuffer_Release(&data);
    PyBuffer_Release(&st);
    PyBuffer_Release(&vst);
    PyBuffer_Release(&vlen);
    PyBuffer_Release(&hit);
    PyBuffer_Release(&masks);
    PyBuffer_Release(&pats);
    PyBuffer_Release(&offs);
    PyBuffer_Release(&widths);
    return result;
}

#define MAX_COLONS 8  /* split_rows: ':' bytes of an entry line (R has 5) */
#define MAX_VALUE 32  /* split_rows: bytes of a value (as the templates' values) */
#define VALUE_BITS 6  /* split_rows: 2^VALUE_BITS short values kept, converted once */

/* each byte's high bit / low 7 bits (split_rows, newlines: 8 bytes at a time) */
static const uint64_t H = 0x8080808080808080ULL, L7 = 0x7F7F7F7F7F7F7F7FULL;

static inline int
blank(unsigned char c)
{
    return c == ' ' || c == '\t';
}

/* number_lines' verdict on the text t[0 : n] (n >= 0) as one token: 1 and its value in
 * *out when every byte is a number byte and float() reads it, else 0 and 0.0 */
static inline int
value_of(const char *t, Py_ssize_t n, double *out)
{
    int number = n > 0;
    for (Py_ssize_t q = 0; q < n && number; q++)
        number = CLASS[(unsigned char)t[q]] == 1;
    *out = 0.0;
    if (number && dpomdp_token_value(t, n, out) == 1)
        return 1;
    *out = 0.0;
    return 0;
}

static PyObject *
split_rows(PyObject *self, PyObject *args)
{
    Py_buffer data, starts, ends, rows;
    int colons, row_form;
    if (!PyArg_ParseTuple(args, "y*y*y*y*ip", &data, &starts, &ends, &rows, &colons,
                          &row_form))
        return NULL;
    PyObject *result = NULL, *hits = NULL, *keys = NULL, *vsts = NULL, *vens = NULL;
    PyObject *vkeys = NULL, *vals = NULL, *goods = NULL;
    Py_ssize_t n_lines = starts.len / 8, n = rows.len / 8, F = colons - 1;
    if (ends.len / 8 != n_lines || colons < 2 || colons > MAX_COLONS) {
        PyErr_SetString(PyExc_ValueError, "split_rows: bad lengths or number of colons");
        goto done;
    }
    hits = PyByteArray_FromStringAndSize(NULL, n);
    keys = PyByteArray_FromStringAndSize(NULL, F * n * 8);
    vsts = PyByteArray_FromStringAndSize(NULL, n * 8);
    vens = PyByteArray_FromStringAndSize(NULL, n * 8);
    vkeys = PyByteArray_FromStringAndSize(NULL, n * 8);
    vals = PyByteArray_FromStringAndSize(NULL, n * 8);
    goods = PyByteArray_FromStringAndSize(NULL, n);
    if (hits == NULL || keys == NULL || vsts == NULL || vens == NULL || vkeys == NULL
        || vals == NULL || goods == NULL)
        goto done;
    const unsigned char *d = (const unsigned char *)data.buf;
    const int64_t *st = starts.buf, *en = ends.buf, *rw = rows.buf;
    unsigned char *hit = (unsigned char *)PyByteArray_AS_STRING(hits);
    uint64_t *ko = (uint64_t *)PyByteArray_AS_STRING(keys);
    int64_t *vs = (int64_t *)PyByteArray_AS_STRING(vsts);
    int64_t *ve = (int64_t *)PyByteArray_AS_STRING(vens);
    uint64_t *vk = (uint64_t *)PyByteArray_AS_STRING(vkeys);
    double *vv = (double *)PyByteArray_AS_STRING(vals);
    char *vg = PyByteArray_AS_STRING(goods);
    /* the values of at most 8 bytes converted last, by their key (direct-mapped: a key
     * and length equal to a slot's are its text, whose value and verdict it holds) */
    uint64_t seen_key[1 << VALUE_BITS];
    int64_t seen_len[1 << VALUE_BITS] = {0};
    double seen_value[1 << VALUE_BITS];
    char seen_good[1 << VALUE_BITS];
    Py_ssize_t m = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        int64_t r = rw[i];
        if (!row_inside(r, n_lines, st, en, data.len)) {
            PyErr_SetString(PyExc_IndexError, "split_rows: a row outside the text");
            goto done;
        }
        int64_t p = st[r], e = en[r], at[MAX_COLONS];
        int k = 0, good = 1;
        /* the ':' of the line (and no '#'), 8 bytes at a time: byte b of word w is c iff
         * byte b of x = w ^ c..c is 0, iff bit 8b + 7 of ~((x & L7) + L7) & ~x is set
         * (exact per byte: no carry between bytes) */
        for (int64_t q = p; q < e && good; q += 8) {
            uint64_t w = word_at(d, data.len, q);
            uint64_t x = w ^ 0x3A3A3A3A3A3A3A3AULL, y = w ^ 0x2323232323232323ULL;
            uint64_t colon = ~((x & L7) + L7) & ~x & H, hash = ~((y & L7) + L7) & ~y & H;
            if (e - q < 8) {  /* the line's last bytes only */
                colon &= low_bytes(e - q);
                hash &= low_bytes(e - q);
            }
            if (hash)
                good = 0;
            for (; colon && good; colon &= colon - 1) {
                if (k == colons)
                    good = 0;
                else
                    at[k++] = q + __builtin_ctzll(colon) / 8;
            }
        }
        hit[i] = 0;
        if (!good || k != colons || at[0] != p + 1)
            continue;
        for (Py_ssize_t f = 0; f < F && good; f++) {  /* field f: between ':' f and f + 1 */
            int64_t a = at[f] + 1, b = at[f + 1];
            while (a < b && blank(d[a]))
                a++;
            while (b > a && blank(d[b - 1]))
                b--;
            if (b - a < 1 || b - a > 8)
                good = 0;
            else  /* (written at m: kept only if the whole line splits) */
                ko[f * n + m] = word_at(d, data.len, a) & low_bytes(b - a);
        }
        int64_t a = at[colons - 1] + 1, b = e;  /* the value: after the last ':' */
        while (a < b && blank(d[a]))
            a++;
        while (b > a && blank(d[b - 1]))
            b--;
        if (!good || (row_form ? b != a : (b - a < 1 || b - a > MAX_VALUE)))
            continue;
        hit[i] = 1;
        vs[m] = a;
        ve[m] = b;
        vk[m] = word_at(d, data.len, a) & low_bytes(b - a);
        int64_t len = b - a;
        unsigned slot = (unsigned)((vk[m] * 0x9E3779B97F4A7C15ULL) >> (64 - VALUE_BITS));
        if (len > 0 && len <= 8 && seen_len[slot] == len && seen_key[slot] == vk[m]) {
            vv[m] = seen_value[slot];  /* a short value seen before: the same text */
            vg[m] = seen_good[slot];
            m++;
            continue;
        }
        vg[m] = (char)value_of((const char *)d + a, len, vv + m);
        if (len <= 8 && len > 0) {
            seen_len[slot] = len;
            seen_key[slot] = vk[m];
            seen_value[slot] = vv[m];
            seen_good[slot] = vg[m];
        }
        m++;
    }
    result = Py_BuildValue("(nOOOOOOO)", m, hits, keys, vsts, vens, vkeys, vals, goods);
done:
    Py_XDECREF(hits);
    Py_XDECREF(keys);
    Py_XDECREF(vsts);
    Py_XDECREF(vens);
    Py_XDECREF(vkeys);
    Py_XDECREF(vals);
    Py_XDECREF(goods);
    PyBuffer_Release(&data);
    PyBuffer_Release(&starts);
    PyBuffer_Release(&ends);
    PyBuffer_Release(&rows);
    return result;
}

static PyObject *
newlines(PyObject *self, PyObject *args)
{
    Py_buffer data;
    Py_ssize_t lo, hi;
    if (!PyArg_ParseTuple(args, "y*nn", &data, &lo, &hi))
        return NULL;
    PyObject *ends = NULL;
    if (lo < 0 || hi > data.len || lo > hi) {
        PyErr_SetString(PyExc_IndexError, "newlines: a piece outside the text");
        goto done;
    }
    const unsigned char *d = (const unsigned char *)data.buf;
    Py_ssize_t count = 0, i = lo;
    /* 8 bytes at a time: with no high bit set, a byte b < 32 iff (b + 0x60) has no high
     * bit, and b == 10 (or 9) iff b ^ 10 (or b ^ 9) is 0 (b + 0x7F has no high bit): exact
     * per byte, no carry between bytes */
    for (; i + 8 <= hi; i += 8) {
        uint64_t w;
        memcpy(&w, d + i, 8);
        if (w & H)
            break;  /* a byte >= 128: the bytewise loop below decides */
        uint64_t low = ~(w + 0x6060606060606060ULL) & H;
        if (!low)
            continue;
        uint64_t x = w ^ 0x0A0A0A0A0A0A0A0AULL, y = w ^ 0x0909090909090909ULL;
        uint64_t nl = ~((x & L7) + L7) & ~x & H, tab = ~((y & L7) + L7) & ~y & H;
        if (low & ~(nl | tab))
            break;  /* another control character: the bytewise loop decides */
        count += __builtin_popcountll(nl);
    }
    for (; i < hi; i++) {
        unsigned char c = d[i];
        if (c < 32 || c >= 128) {
            if (c == 10)
                count++;
            else if (c != 9) {
                Py_INCREF(Py_None);
                ends = Py_None;
                goto done;
            }
        }
    }
    ends = PyByteArray_FromStringAndSize(NULL, count * 8);
    if (ends == NULL)
        goto done;
    int64_t *out = (int64_t *)PyByteArray_AS_STRING(ends);
    Py_ssize_t j = lo;  /* every byte is now known < 128: the newlines of each word */
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    for (; j + 8 <= hi; j += 8) {
        uint64_t w;
        memcpy(&w, d + j, 8);
        uint64_t x = w ^ 0x0A0A0A0A0A0A0A0AULL;
        uint64_t nl = ~((x & L7) + L7) & ~x & H;
        while (nl) {  /* byte k of the word: bit 8k + 7 */
            *out++ = j + __builtin_ctzll(nl) / 8;
            nl &= nl - 1;
        }
    }
#endif
    for (; j < hi; j++)
        if (d[j] == '\n')
            *out++ = j;
done:
    PyBuffer_Release(&data);
    return ends;
}

static PyMethodDef METHODS[] = {
    {"newlines", newlines, METH_VARARGS,
     "newlines(data, lo, hi) -> ends or None: the newline positions of data[lo:hi] (int64 "
     "bytearray), None if it holds a byte >= 128 or a control character but newline, tab."},
    {"match_rows", match_rows, METH_VARARGS,
     "match_rows(data, st, vst, vlen, hit, masks, pats, offsets, widths) -> (m, keys, vkey): "
     "one line template checked on every line (hit cleared where it fails)."},
    {"split_rows", split_rows, METH_VARARGS,
     "split_rows(data, starts, ends, rows, colons, row_form) -> (m, hit, keys, vst, ven, "
     "vkey, values, good): the entry lines rows split at their ':' (fields of 1..8 bytes, "
     "keyed; the values converted)."},
    {"number_lines", number_lines, METH_VARARGS,
     "number_lines(data, starts, ends, rows) -> (values, counts, valid): the numbers of the "
     "lines rows (bytearrays: float64, int64 per row, uint8 per row)."},
    {"word_codes", word_codes, METH_VARARGS,
     "word_codes(keys) -> (codes, rep): the codes of uint64 keys in order of first "
     "appearance and each code's first position (int64 bytearrays)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef MODULE = {PyModuleDef_HEAD_INIT, "_dpomdp_kernels",
                                    "The compiled kernels of the .dpomdp reader.", -1,
                                    METHODS};

PyMODINIT_FUNC
PyInit__dpomdp_kernels(void)
{
    for (int c = 0; c < 256; c++)
        CLASS[c] = 2;
    CLASS[' '] = CLASS['\t'] = 0;
    for (const char *q = "0123456789eE+-."; *q; q++)
        CLASS[(unsigned char)*q] = 1;
    return PyModule_Create(&MODULE);
}
