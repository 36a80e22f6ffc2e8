/* Kernels of the response calibration (see _stack.py, quality.py and debevec1997.py):
 *
 * - subsample: the population's regular subset of a frame (prepare_stack);
 * - partner_hist: the partner statistics of two 8-bit frames, every channel in one pass
 *   (clip_histograms);
 * - observations, sampler_weights: the observation masks, counts and value bins of a population,
 *   and the value-stratified sampler's inclusion weights (sample_pixels);
 * - immerkaer: the noise estimate's operator at the sample pixels (estimate_noise_codes);
 * - pair_products, reduce_pairs, rne_vectors: Debevec's reduced normal equations.
 *
 * Each computes exactly what the numpy/OpenCV fallback computes (integer counts and sums,
 * maxima, or floating-point sums in the same order); the GIL is released.
 */
/* The sums must round as numpy's do: no fused multiply-adds (a compiler may contract a * b + c
 * where the target has them) */
#if defined(__clang__)
#pragma clang fp contract(off)
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdint.h>
#include <limits.h>

/* Partner statistics of a pair of 8-bit frames without the joint table: for every counted pixel
 * i and channel c, at level a = a[i, c], the count, the sum of b[i, c] and the sum of its square.
 * The three are packed into one 64-bit word per (channel, level): the count in bits 0-13, the
 * sum in bits 14-34, the sum of squares in bits 35-63, so one increment (a table entry of b)
 * updates all three; the fields cannot overflow within a chunk of PACK_CHUNK pixels (at most
 * 8192 x 255 < 2^21 and 8192 x 255^2 < 2^29), after which they are unpacked into int64 totals.
 * Four tables, by pixel (i mod 4), so that a run of pixels at one level (a flat region) does
 * not make each increment wait on the previous one; all of it (24 KB for RGB) stays in L1. */
#define PACK_CHUNK 8192
#define PACK_S1 14
#define PACK_S2 35

/* The chunk's tables (NTAB by pixel, C x 256 words each) into the int64 totals, then zeroed. */
#ifndef NTAB
#define NTAB 4
#endif
static void unpack(uint64_t *tab, Py_ssize_t C, int64_t *stats)
{
    const Py_ssize_t T = C * 256;
    for (Py_ssize_t e = 0; e < T; e++) {
        int64_t n = 0, s1 = 0, s2 = 0;
        for (int q = 0; q < NTAB; q++) {
            const uint64_t w = tab[q * T + e];
            n += (int64_t)(w & 0x3FFFu);
            s1 += (int64_t)((w >> PACK_S1) & 0x1FFFFFu);
            s2 += (int64_t)(w >> PACK_S2);
            tab[q * T + e] = 0;
        }
        stats[e] += n;
        stats[T + e] += s1;
        stats[2 * T + e] += s2;
    }
}

static void partner_count(const uint8_t *a, const uint8_t *b, const uint8_t *m, Py_ssize_t n, Py_ssize_t C,
                          int64_t *stats, int64_t *hb, uint64_t *tab)
{
    uint64_t inc[256];
    for (int v = 0; v < 256; v++)
        inc[v] = 1u | ((uint64_t)v << PACK_S1) | ((uint64_t)(v * v) << PACK_S2);
    const Py_ssize_t T = C * 256;
    for (Py_ssize_t e = 0; e < NTAB * T; e++)
        tab[e] = 0;
    /* pixel by pixel, every channel (each pixel's 2C bytes read once); NTAB tables by pixel
     * (i mod NTAB): a run of one level does not chain the increments */
    for (Py_ssize_t i0 = 0; i0 < n; i0 += PACK_CHUNK) {
        const Py_ssize_t i1 = i0 + PACK_CHUNK < n ? i0 + PACK_CHUNK : n;
        if (C == 3) {
            for (Py_ssize_t i = i0; i < i1; i++) {
                uint64_t *t = tab + (i & (NTAB - 1)) * 768;
                const uint8_t *pa = a + 3 * i, *pb = b + 3 * i;
                const uint64_t k = m ? 0 - (uint64_t)(m[i] != 0) : ~(uint64_t)0;
                t[pa[0]] += inc[pb[0]] & k;
                t[256 + pa[1]] += inc[pb[1]] & k;
                t[512 + pa[2]] += inc[pb[2]] & k;
            }
        } else {
            for (Py_ssize_t i = i0; i < i1; i++) {
                uint64_t *t = tab + (i & (NTAB - 1)) * T;
                const uint8_t *pa = a + C * i, *pb = b + C * i;
                const uint64_t k = m ? 0 - (uint64_t)(m[i] != 0) : ~(uint64_t)0;
                for (Py_ssize_t c = 0; c < C; c++)
                    t[c * 256 + pa[c]] += inc[pb[c]] & k;
            }
        }
        unpack(tab, C, stats);
    }
    if (hb) { /* the shorter frame's histogram: its counts in the same tables */
        for (Py_ssize_t i0 = 0; i0 < n; i0 += PACK_CHUNK) {
            const Py_ssize_t i1 = i0 + PACK_CHUNK < n ? i0 + PACK_CHUNK : n;
            for (Py_ssize_t i = i0; i < i1; i++) {
                uint64_t *t = tab + (i & (NTAB - 1)) * T;
                const uint8_t *pb = b + C * i;
                const uint64_t k = m ? (uint64_t)(m[i] != 0) : 1u;
                for (Py_ssize_t c = 0; c < C; c++)
                    t[c * 256 + pb[c]] += k;
            }
            for (Py_ssize_t e = 0; e < T; e++) {
                int64_t h = 0;
                for (int q = 0; q < NTAB; q++) {
                    h += (int64_t)tab[q * T + e];
                    tab[q * T + e] = 0;
                }
                hb[e] += h;
            }
        }
    }
}

PyDoc_STRVAR(partner_hist_doc,
             "partner_hist(a, b, mask, channels, stats, hist_b)\n\n"
             "For interleaved uint8 frames a and b (n x channels bytes each) and every pixel i with\n"
             "mask[i] != 0 (mask: n uint8 bytes, or None for every pixel), add to stats (writable int64,\n"
             "3 x channels x 256) at [0, c, a[i, c]] 1, at [1, c, a[i, c]] b[i, c] and at [2, c, a[i, c]]\n"
             "b[i, c]^2: the rows' count, sum and sum of squares of the joint histogram of a and b; and,\n"
             "unless hist_b is None, 1 to hist_b (writable int64, channels x 256) at [c, b[i, c]].\n"
             "Releases the GIL.");

static PyObject *partner_hist(PyObject *self, PyObject *args)
{
    Py_buffer a, b, stats, m = {0}, hb = {0};
    PyObject *m_obj = Py_None, *hb_obj = Py_None, *result = NULL;
    Py_ssize_t C;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*Onw*O", &a, &b, &m_obj, &C, &stats, &hb_obj))
        return NULL;
    if (m_obj != Py_None && PyObject_GetBuffer(m_obj, &m, PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    if (hb_obj != Py_None && PyObject_GetBuffer(hb_obj, &hb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE) < 0)
        goto done;
    {
        const Py_ssize_t n = C > 0 ? a.len / C : 0;
        if (C < 1 || a.len != b.len || a.len != n * C || (m.obj && m.len != n) ||
            stats.len != 3 * C * 256 * (Py_ssize_t)sizeof(int64_t) ||
            (hb.obj && hb.len != C * 256 * (Py_ssize_t)sizeof(int64_t))) {
            PyErr_Format(PyExc_ValueError,
                         "expected two frames of n x %zd bytes, a mask of n bytes or None, a 3 x %zd x 256 "
                         "int64 table and a %zd x 256 int64 table or None, got %zd and %zd bytes, a mask of "
                         "%zd and tables of %zd and %zd bytes",
                         C, C, C, a.len, b.len, m.obj ? m.len : (Py_ssize_t)-1, stats.len,
                         hb.obj ? hb.len : (Py_ssize_t)-1);
            goto done;
        }
        uint64_t *tab = (uint64_t *)PyMem_RawMalloc((size_t)(NTAB * C * 256) * sizeof(uint64_t));
        if (!tab) {
            PyErr_NoMemory();
            goto done;
        }
        const uint8_t *pa = (const uint8_t *)a.buf, *pb = (const uint8_t *)b.buf;
        const uint8_t *pm = m.obj ? (const uint8_t *)m.buf : NULL;
        int64_t *ps = (int64_t *)stats.buf, *ph = hb.obj ? (int64_t *)hb.buf : NULL;
        Py_BEGIN_ALLOW_THREADS
        partner_count(pa, pb, pm, n, C, ps, ph, tab);
        Py_END_ALLOW_THREADS
        PyMem_RawFree(tab);
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&a);
    PyBuffer_Release(&b);
    PyBuffer_Release(&stats);
    if (m.obj)
        PyBuffer_Release(&m);
    if (hb.obj)
        PyBuffer_Release(&hb);
    return result;
}

/* Observation masks of one channel of a population (P, n, C) of levels (uint8 or uint16), pixel by
 * pixel: a level is an observation when it is strictly between black and sat and the pixel was
 * not at or above sat at any shorter exposure nor at or below black at any longer one (the two
 * running ORs of _stack.observation_mask). Also each pixel's number of observations and, for the
 * sampler, its value bin per exposure (pixel-major, n x P bytes), bin n_bins where it is not
 * observed. */
#define OBS_BLOCK 1024
#define OBSERVATIONS(NAME, T)                                                                                  \
    static void NAME(const T *restrict lev, Py_ssize_t P, Py_ssize_t n, Py_ssize_t C, Py_ssize_t c,           \
                     Py_ssize_t black, Py_ssize_t sat, Py_ssize_t n_bins, const uint8_t *restrict bin_of,     \
                     uint8_t *restrict obs, int64_t *restrict n_obs, uint8_t *restrict code,                  \
                     uint8_t *restrict o, T *restrict v)                                                      \
    {                                                                                                          \
        /* a block of pixels at a time: its levels gathered exposure by exposure (P x OBS_BLOCK,       \
         * contiguous), then the running ORs on contiguous rows (vectorised), all of it in L1 */       \
        uint8_t run[OBS_BLOCK];                                                                                \
        uint16_t cnt[OBS_BLOCK];                                                                               \
        const T lo = (T)(black < 0 ? 0 : black), hi = (T)sat;                                                  \
        const int no_black = black < 0;                                                                        \
        for (Py_ssize_t i0 = 0; i0 < n; i0 += OBS_BLOCK) {                                                     \
            const Py_ssize_t nb = n - i0 < OBS_BLOCK ? n - i0 : OBS_BLOCK;                                     \
            for (Py_ssize_t j = 0; j < P; j++) {                                                               \
                const T *lj = lev + (j * n + i0) * C + c;                                                      \
                T *vj = v + j * OBS_BLOCK;                                                                     \
                for (Py_ssize_t i = 0; i < nb; i++)                                                            \
                    vj[i] = lj[i * C];                                                                         \
            }                                                                                                  \
            for (Py_ssize_t i = 0; i < nb; i++)                                                                \
                run[i] = 0;                                                                                    \
            for (Py_ssize_t j = 0; j < P; j++) {                                                               \
                const T *vj = v + j * OBS_BLOCK;                                                               \
                uint8_t *oj = o + j * OBS_BLOCK;                                                               \
                for (Py_ssize_t i = 0; i < nb; i++) {                                                          \
                    run[i] |= (uint8_t)(vj[i] >= hi);                                                          \
                    oj[i] = (uint8_t)(run[i] ^ 1u);                                                            \
                }                                                                                              \
            }                                                                                                  \
            for (Py_ssize_t i = 0; i < nb; i++) {                                                              \
                run[i] = 0;                                                                                    \
                cnt[i] = 0;                                                                                    \
            }                                                                                                  \
            for (Py_ssize_t j = P - 1; j >= 0; j--) {                                                          \
                const T *vj = v + j * OBS_BLOCK;                                                               \
                uint8_t *oj = o + j * OBS_BLOCK, *obj = obs + j * n + i0;                                      \
                for (Py_ssize_t i = 0; i < nb; i++) {                                                          \
                    run[i] |= (uint8_t)(!no_black & (vj[i] <= lo));                                            \
                    const uint8_t ok = oj[i] & (uint8_t)(run[i] ^ 1u);                                         \
                    oj[i] = ok;                                                                                \
                    obj[i] = ok;                                                                               \
                    cnt[i] += ok;                                                                              \
                }                                                                                              \
            }                                                                                                  \
            for (Py_ssize_t i = 0; i < nb; i++)                                                                \
                n_obs[i0 + i] = cnt[i];                                                                        \
            for (Py_ssize_t i = 0; i < nb; i++) {                                                              \
                uint8_t *ci = code + (i0 + i) * P;                                                             \
                for (Py_ssize_t j = 0; j < P; j++)                                                             \
                    ci[j] = o[j * OBS_BLOCK + i] ? bin_of[v[j * OBS_BLOCK + i]] : (uint8_t)n_bins;             \
            }                                                                                                  \
        }                                                                                                      \
    }
OBSERVATIONS(observations8, uint8_t)
OBSERVATIONS(observations16, uint16_t)
#undef OBSERVATIONS

PyDoc_STRVAR(observations_doc,
             "observations(levels, itemsize, P, n, C, c, black, sat, n_bins, L, obs, n_obs, code)\n\n"
             "levels: a (P, n, C) C-contiguous uint8 (itemsize 1) or uint16 (2) buffer, exposures by\n"
             "increasing time. Fills obs (writable (P, n) bytes) with the observation mask of channel c\n"
             "(black < level < sat, and neither saturated at a shorter exposure nor black at a longer\n"
             "one), n_obs (writable n int64) with each pixel's observations and code (writable (n, P)\n"
             "bytes) with the value bin level * n_bins // L of each observation, n_bins (< 255) where\n"
             "there is none. Releases the GIL.");

static PyObject *observations(PyObject *self, PyObject *args)
{
    Py_buffer lev, obs, n_obs, code;
    Py_ssize_t itemsize, P, n, C, c, black, sat, n_bins, L;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nnnnnnnnnw*w*w*", &lev, &itemsize, &P, &n, &C, &c, &black, &sat, &n_bins, &L,
                          &obs, &n_obs, &code))
        return NULL;
    {
        const int bad = (itemsize != 1 && itemsize != 2) || P < 1 || n < 0 || C < 1 || c < 0 || c >= C ||
                        P > 65535 || n_bins < 1 || n_bins > 254 || L < 1 || sat < 0 || black >= sat ||
                        sat > (itemsize == 1 ? 255 : 65535) ||
                        lev.len != P * n * C * itemsize ||
                        obs.len != P * n || n_obs.len != n * (Py_ssize_t)sizeof(int64_t) || code.len != n * P;
        if (bad) {
            PyErr_Format(PyExc_ValueError,
                         "expected (P, n, C) levels of itemsize 1 or 2, a (P, n) mask, n int64 counts and (n, P) "
                         "codes, 1 <= n_bins <= 254, got P %zd, n %zd, C %zd, c %zd, itemsize %zd, n_bins %zd and "
                         "%zd, %zd, %zd, %zd bytes",
                         P, n, C, c, itemsize, n_bins, lev.len, obs.len, n_obs.len, code.len);
            goto done;
        }
        const Py_ssize_t n_codes = itemsize == 1 ? 256 : 65536;
        uint8_t *bin_of = (uint8_t *)PyMem_RawMalloc((size_t)n_codes);
        uint8_t *o = (uint8_t *)PyMem_RawMalloc((size_t)(P * OBS_BLOCK));
        void *v = PyMem_RawMalloc((size_t)(P * OBS_BLOCK * itemsize));
        if (!bin_of || !o || !v) {
            PyMem_RawFree(bin_of);
            PyMem_RawFree(o);
            PyMem_RawFree(v);
            PyErr_NoMemory();
            goto done;
        }
        for (Py_ssize_t q = 0; q < n_codes; q++) {
            const Py_ssize_t b = q * n_bins / L;
            bin_of[q] = (uint8_t)(b < n_bins ? b : n_bins - 1);
        }
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 1)
            observations8((const uint8_t *)lev.buf, P, n, C, c, black, sat, n_bins, bin_of, (uint8_t *)obs.buf,
                          (int64_t *)n_obs.buf, (uint8_t *)code.buf, o, (uint8_t *)v);
        else
            observations16((const uint16_t *)lev.buf, P, n, C, c, black, sat, n_bins, bin_of, (uint8_t *)obs.buf,
                           (int64_t *)n_obs.buf, (uint8_t *)code.buf, o, (uint16_t *)v);
        Py_END_ALLOW_THREADS
        PyMem_RawFree(bin_of);
        PyMem_RawFree(o);
        PyMem_RawFree(v);
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&lev);
    PyBuffer_Release(&obs);
    PyBuffer_Release(&n_obs);
    PyBuffer_Release(&code);
    return result;
}

/* p[k] = max over exposures j where candidate k is observed of 1 / max(1, count of observed
 * candidates of exposure j in k's value bin), from the codes of observations() (bin n_bins: not
 * observed, weight 0): one pass counting, one taking the maximum, each reading a candidate's P
 * codes in a row. Two partial counts by candidate parity: neighbours share a bin. */
static void code_weights(const uint8_t *code, const int64_t *cand, Py_ssize_t P, Py_ssize_t m, Py_ssize_t n_bins,
                         int64_t *counts, double *p, int64_t *part, double *inv)
{
    const Py_ssize_t B = n_bins + 1, T = P * B;
    for (Py_ssize_t e = 0; e < 2 * T; e++)
        part[e] = 0;
    for (Py_ssize_t k = 0; k < m; k++) {
        const uint8_t *row = code + cand[k] * P;
        int64_t *pk = part + (k & 1) * T;
        for (Py_ssize_t j = 0; j < P; j++)
            pk[j * B + row[j]]++;
    }
    for (Py_ssize_t j = 0; j < P; j++) {
        for (Py_ssize_t b = 0; b < n_bins; b++) {
            const int64_t cjb = part[j * B + b] + part[T + j * B + b];
            counts[j * n_bins + b] = cjb;
            inv[j * B + b] = 1.0 / (double)(cjb > 1 ? cjb : 1);
        }
        inv[j * B + n_bins] = 0.0;
    }
    for (Py_ssize_t k = 0; k < m; k++) {
        const uint8_t *row = code + cand[k] * P;
        double mx = 0.0;
        for (Py_ssize_t j = 0; j < P; j++) {
            const double t = inv[j * B + row[j]];
            mx = t > mx ? t : mx;
        }
        p[k] = mx;
    }
}

PyDoc_STRVAR(sampler_weights_doc,
             "sampler_weights(code, P, n, n_bins, cand, counts, p)\n\n"
             "code: (n, P) bytes from observations(); cand: m int64 pixel indices in [0, n); counts:\n"
             "writable int64 (P x n_bins); p: writable float64 (m). Fills counts with the observed\n"
             "candidates per exposure and value bin, and p[k] with the largest 1 / max(1, count) over\n"
             "the exposures where candidate k is observed (0 where none). Releases the GIL.");

static PyObject *sampler_weights(PyObject *self, PyObject *args)
{
    Py_buffer code, cand, counts, p;
    Py_ssize_t P, n, n_bins;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nnny*w*w*", &code, &P, &n, &n_bins, &cand, &counts, &p))
        return NULL;
    {
        const Py_ssize_t m = cand.len / (Py_ssize_t)sizeof(int64_t);
        int bad = P < 1 || n < 0 || n_bins < 1 || n_bins > 254 || code.len != n * P ||
                  cand.len != m * (Py_ssize_t)sizeof(int64_t) ||
                  counts.len != P * n_bins * (Py_ssize_t)sizeof(int64_t) || p.len != m * (Py_ssize_t)sizeof(double);
        const int64_t *ck = (const int64_t *)cand.buf;
        for (Py_ssize_t k = 0; k < m && !bad; k++)
            bad = ck[k] < 0 || ck[k] >= n;
        if (!bad) { /* the largest code, without a branch (vectorised): bins index the tables below */
            const uint8_t *cb = (const uint8_t *)code.buf;
            uint8_t top = 0;
            for (Py_ssize_t e = 0; e < code.len; e++)
                top = cb[e] > top ? cb[e] : top;
            bad = top > n_bins;
        }
        if (bad) {
            PyErr_Format(PyExc_ValueError,
                         "expected (n, P) codes in 0..n_bins, candidate indices in [0, n), P x n_bins int64 "
                         "counts and one float64 per candidate, got P %zd, n %zd, n_bins %zd and %zd, %zd, %zd, "
                         "%zd bytes",
                         P, n, n_bins, code.len, cand.len, counts.len, p.len);
            goto done;
        }
        int64_t *part = (int64_t *)PyMem_RawMalloc((size_t)(2 * P * (n_bins + 1)) * sizeof(int64_t));
        double *inv = (double *)PyMem_RawMalloc((size_t)(P * (n_bins + 1)) * sizeof(double));
        if (!part || !inv) {
            PyMem_RawFree(part);
            PyMem_RawFree(inv);
            PyErr_NoMemory();
            goto done;
        }
        Py_BEGIN_ALLOW_THREADS
        code_weights((const uint8_t *)code.buf, ck, P, m, n_bins, (int64_t *)counts.buf, (double *)p.buf, part, inv);
        Py_END_ALLOW_THREADS
        PyMem_RawFree(part);
        PyMem_RawFree(inv);
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&code);
    PyBuffer_Release(&cand);
    PyBuffer_Release(&counts);
    PyBuffer_Release(&p);
    return result;
}

PyDoc_STRVAR(pair_products_doc,
             "pair_products(rows, cols, vals, inv_s, P, L, out)\n\n"
             "For observations listed pixel by pixel (rows: int64 pixel of each, non-decreasing; cols:\n"
             "int64 level in [0, L); vals, inv_s: float64 weight and 1 / its pixel's total weight), add\n"
             "vals[e] * vals[e + d] * inv_s[e] to out[cols[e] * L + cols[e + d]] (out: writable float64\n"
             "L x L) for every pair e, e + d of one pixel, d = 1 .. P - 1 in that order (the order of\n"
             "Debevec's reduced normal equations in numpy, so the sums are the same). Releases the GIL.");

static PyObject *pair_products(PyObject *self, PyObject *args)
{
    Py_buffer rows, cols, vals, inv_s, out;
    Py_ssize_t P, L;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*nnw*", &rows, &cols, &vals, &inv_s, &P, &L, &out))
        return NULL;
    {
        const Py_ssize_t m = rows.len / (Py_ssize_t)sizeof(int64_t);
        const int64_t *r = (const int64_t *)rows.buf, *k = (const int64_t *)cols.buf;
        int bad = P < 1 || L < 1 || rows.len != m * (Py_ssize_t)sizeof(int64_t) || cols.len != rows.len ||
                  vals.len != m * (Py_ssize_t)sizeof(double) || inv_s.len != vals.len ||
                  out.len != L * L * (Py_ssize_t)sizeof(double);
        for (Py_ssize_t e = 0; e < m && !bad; e++)
            bad = k[e] < 0 || k[e] >= L || (e > 0 && r[e] < r[e - 1]);
        if (bad) {
            PyErr_Format(PyExc_ValueError,
                         "expected m int64 rows (non-decreasing) and levels in [0, %zd), m float64 weights and "
                         "inverse totals and a %zd x %zd float64 table, got %zd, %zd, %zd, %zd and %zd bytes",
                         L, L, L, rows.len, cols.len, vals.len, inv_s.len, out.len);
            goto done;
        }
        const double *v = (const double *)vals.buf, *is = (const double *)inv_s.buf;
        double *o = (double *)out.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t d = 1; d < P; d++) {
            int any = 0;
            for (Py_ssize_t e = 0; e + d < m; e++) {
                if (r[e] != r[e + d])
                    continue;
                o[k[e] * L + k[e + d]] += v[e] * v[e + d] * is[e];
                any = 1;
            }
            if (!any)
                break;
        }
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&rows);
    PyBuffer_Release(&cols);
    PyBuffer_Release(&vals);
    PyBuffer_Release(&inv_s);
    PyBuffer_Release(&out);
    return result;
}

PyDoc_STRVAR(reduce_pairs_doc,
             "reduce_pairs(M, diag, L)\n\n"
             "In place on M (writable float64 L x L): M <- -(M + M^T) + diag(diag) (diag: L float64), the\n"
             "same operations as numpy's H = M + M.T; negative(H); H[i, i] += diag[i], in 64 x 64 blocks\n"
             "(numpy's transposed read of a 512 KB table misses the cache).");

static PyObject *reduce_pairs(PyObject *self, PyObject *args)
{
    Py_buffer mb, db;
    Py_ssize_t L;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "w*y*n", &mb, &db, &L))
        return NULL;
    if (L < 1 || mb.len != L * L * (Py_ssize_t)sizeof(double) || db.len != L * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError, "expected a %zd x %zd float64 table and %zd float64 diagonal, got %zd and %zd bytes",
                     L, L, L, mb.len, db.len);
        goto done;
    }
    {
        double *M = (double *)mb.buf;
        const double *d = (const double *)db.buf;
        const Py_ssize_t B = 64;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i0 = 0; i0 < L; i0 += B)
            for (Py_ssize_t j0 = i0; j0 < L; j0 += B)
                for (Py_ssize_t i = i0; i < i0 + B && i < L; i++)
                    for (Py_ssize_t j = (j0 > i + 1 ? j0 : i + 1); j < j0 + B && j < L; j++) {
                        const double h = -(M[i * L + j] + M[j * L + i]);
                        M[i * L + j] = h;
                        M[j * L + i] = h;
                    }
        for (Py_ssize_t i = 0; i < L; i++)
            M[i * L + i] = -(M[i * L + i] + M[i * L + i]) + d[i];
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&mb);
    PyBuffer_Release(&db);
    return result;
}

/* Immerkaer's noise operator at the 6 x 6 neighbourhoods (rows r-2..r+3, columns c-2..c+3) of
 * pixels of one frame (quality.estimate_noise_codes): where every code of the neighbourhood is in
 * [lo, hi), |M * centre 3 x 3| and |M * the 3 x 3 of 2 x 2 block means|, M = [1 -2 1; -2 4 -2;
 * 1 -2 1]. Integer sums (the block means' sum times 0.25 at the end): the same values as numpy's
 * exact float32 arithmetic. */
#define IMMERKAER(NAME, T)                                                                                     \
    static Py_ssize_t NAME(const T *restrict im, Py_ssize_t W, Py_ssize_t nch, Py_ssize_t ch,                  \
                           const int64_t *restrict r, const int64_t *restrict col, const uint8_t *restrict take, \
                           Py_ssize_t m, int64_t lo, int64_t hi, double *restrict o1, double *restrict o2)   \
    {                                                                                                          \
        static const int Mk[3][3] = {{1, -2, 1}, {-2, 4, -2}, {1, -2, 1}};                                     \
        Py_ssize_t k = 0;                                                                                      \
        for (Py_ssize_t p = 0; p < m; p++) {                                                                   \
            /* the rows of a pixel 8 ahead (they are scattered over the frame: memory latency) */           \
            if (p + 8 < m && take[p + 8]) {                                                                    \
                const T *ahead = im + ((r[p + 8] - 2) * W + (col[p + 8] - 2)) * nch;                           \
                for (int y = 0; y < 6; y++) {                                                                  \
                    __builtin_prefetch(ahead + y * W * nch);                                                   \
                    __builtin_prefetch(ahead + y * W * nch + 6 * nch - 1);                                     \
                }                                                                                              \
            }                                                                                                  \
            if (!take[p])                                                                                      \
                continue;                                                                                      \
            const T *base = im + ((r[p] - 2) * W + (col[p] - 2)) * nch + ch;                                   \
            int64_t v[6][6], mn = INT64_MAX, mx = INT64_MIN;                                                   \
            for (int y = 0; y < 6; y++)                                                                        \
                for (int x = 0; x < 6; x++) {                                                                  \
                    const int64_t q = (int64_t)base[(y * W + x) * nch];                                        \
                    v[y][x] = q;                                                                               \
                    mn = q < mn ? q : mn;                                                                      \
                    mx = q > mx ? q : mx;                                                                      \
                }                                                                                              \
            if (mn < lo || mx >= hi)                                                                           \
                continue;                                                                                      \
            int64_t s1 = 0, s2 = 0;                                                                            \
            for (int a = 0; a < 3; a++)                                                                        \
                for (int b = 0; b < 3; b++) {                                                                  \
                    s1 += Mk[a][b] * v[1 + a][1 + b];                                                          \
                    s2 += Mk[a][b] * (v[2 * a][2 * b] + v[2 * a][2 * b + 1] + v[2 * a + 1][2 * b] +            \
                                      v[2 * a + 1][2 * b + 1]);                                                \
                }                                                                                              \
            o1[k] = (double)(s1 < 0 ? -s1 : s1);                                                               \
            o2[k] = (double)(s2 < 0 ? -s2 : s2) * 0.25;                                                        \
            k++;                                                                                               \
        }                                                                                                      \
        return k;                                                                                              \
    }
IMMERKAER(immerkaer8, uint8_t)
IMMERKAER(immerkaer16, uint16_t)
#undef IMMERKAER

PyDoc_STRVAR(immerkaer_doc,
             "immerkaer(image, itemsize, H, W, nch, ch, r, col, take, lo, hi, out1, out2) -> int\n\n"
             "image: a C-contiguous (H, W, nch) uint8 (itemsize 1) or uint16 (2) buffer; r, col: m int64\n"
             "pixel rows and columns with 2 <= r < H - 3 and 2 <= col < W - 3; take: m bytes (0: skip the\n"
             "pixel). For each taken pixel whose 6 x 6 neighbourhood of channel ch has every code in\n"
             "[lo, hi), writes |M * centre 3 x 3| to out1 and |M * 3 x 3 of 2 x 2 block means| to out2\n"
             "(writable float64, at least m each), in pixel order; returns how many. Releases the GIL.");

static PyObject *immerkaer(PyObject *self, PyObject *args)
{
    Py_buffer im, rb, cb, tb, o1, o2;
    Py_ssize_t itemsize, H, W, nch, ch;
    long long lo, hi;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nnnnny*y*y*LLw*w*", &im, &itemsize, &H, &W, &nch, &ch, &rb, &cb, &tb, &lo, &hi,
                          &o1, &o2))
        return NULL;
    {
        const Py_ssize_t m = rb.len / (Py_ssize_t)sizeof(int64_t);
        const int64_t *r = (const int64_t *)rb.buf, *c = (const int64_t *)cb.buf;
        int bad = (itemsize != 1 && itemsize != 2) || H < 6 || W < 6 || nch < 1 || ch < 0 || ch >= nch ||
                  im.len != H * W * nch * itemsize || rb.len != m * (Py_ssize_t)sizeof(int64_t) ||
                  cb.len != rb.len || tb.len != m || o1.len < m * (Py_ssize_t)sizeof(double) ||
                  o2.len < m * (Py_ssize_t)sizeof(double);
        for (Py_ssize_t p = 0; p < m && !bad; p++)
            bad = r[p] < 2 || r[p] >= H - 3 || c[p] < 2 || c[p] >= W - 3;
        if (bad) {
            PyErr_Format(PyExc_ValueError,
                         "expected an (H, W, nch) image of itemsize 1 or 2, m int64 rows and columns at least 2 "
                         "from the top/left and 3 from the bottom/right edge, m take bytes and two outputs of "
                         "m float64, got H %zd, W %zd, nch %zd, ch %zd, itemsize %zd and %zd, %zd, %zd, %zd, "
                         "%zd, %zd bytes",
                         H, W, nch, ch, itemsize, im.len, rb.len, cb.len, tb.len, o1.len, o2.len);
            goto done;
        }
        Py_ssize_t k;
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 1)
            k = immerkaer8((const uint8_t *)im.buf, W, nch, ch, r, c, (const uint8_t *)tb.buf, m, lo, hi,
                           (double *)o1.buf, (double *)o2.buf);
        else
            k = immerkaer16((const uint16_t *)im.buf, W, nch, ch, r, c, (const uint8_t *)tb.buf, m, lo, hi,
                            (double *)o1.buf, (double *)o2.buf);
        Py_END_ALLOW_THREADS
        result = PyLong_FromSsize_t(k);
    }
done:
    PyBuffer_Release(&im);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&o1);
    PyBuffer_Release(&o2);
    return result;
}

PyDoc_STRVAR(rne_vectors_doc,
             "rne_vectors(z, a, log_t, s, abs_, N, P, L, diag, c1, c2)\n\n"
             "For the observations a[i, j] > 0 of (N, P) levels z (int64) and squared weights a (float64),\n"
             "row by row (numpy's boolean-mask order), with s and abs_ (N float64) the rows' sums of a and\n"
             "of a * log_t: adds a - a * a / s[i] to diag, a * log_t[j] to c1 and a * (abs_[i] / s[i]) to c2\n"
             "(writable float64, L each) at level z[i, j]: the three np.bincount sums of\n"
             "debevec1997.reduced_normal_equations, in the same order. Releases the GIL.");

static PyObject *rne_vectors(PyObject *self, PyObject *args)
{
    Py_buffer zb, ab, tb, sb, qb, db, c1b, c2b;
    Py_ssize_t N, P, L;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*nnnw*w*w*", &zb, &ab, &tb, &sb, &qb, &N, &P, &L, &db, &c1b, &c2b))
        return NULL;
    {
        const int64_t *z = (const int64_t *)zb.buf;
        int bad = N < 0 || P < 1 || L < 1 || zb.len != N * P * (Py_ssize_t)sizeof(int64_t) ||
                  ab.len != N * P * (Py_ssize_t)sizeof(double) || tb.len != P * (Py_ssize_t)sizeof(double) ||
                  sb.len != N * (Py_ssize_t)sizeof(double) || qb.len != sb.len ||
                  db.len != L * (Py_ssize_t)sizeof(double) || c1b.len != db.len || c2b.len != db.len;
        for (Py_ssize_t e = 0; e < N * P && !bad; e++)
            bad = z[e] < 0 || z[e] >= L;
        if (bad) {
            PyErr_Format(PyExc_ValueError,
                         "expected (N, P) int64 levels in [0, L) and float64 weights, P log times, N row sums and "
                         "three outputs of L float64, got N %zd, P %zd, L %zd and %zd, %zd, %zd, %zd, %zd, %zd bytes",
                         N, P, L, zb.len, ab.len, tb.len, sb.len, db.len, c1b.len);
            goto done;
        }
        const double *a = (const double *)ab.buf, *lt = (const double *)tb.buf, *sv = (const double *)sb.buf,
                     *qv = (const double *)qb.buf;
        double *d = (double *)db.buf, *c1 = (double *)c1b.buf, *c2 = (double *)c2b.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < N; i++) {
            const double inv = 1.0 / sv[i], q = qv[i] / sv[i];
            for (Py_ssize_t j = 0; j < P; j++) {
                const double v = a[i * P + j];
                if (!(v > 0.0))
                    continue;
                const int64_t l = z[i * P + j];
                d[l] += v - v * v * inv;
                c1[l] += v * lt[j];
                c2[l] += v * q;
            }
        }
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&zb);
    PyBuffer_Release(&ab);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&qb);
    PyBuffer_Release(&db);
    PyBuffer_Release(&c1b);
    PyBuffer_Release(&c2b);
    return result;
}

PyDoc_STRVAR(subsample_doc,
             "subsample(image, itemsize, H, W, nch, C, oy, ox, s, out)\n\n"
             "image: a C-contiguous (H, W, nch) buffer of itemsize 1 or 2; out: writable (h, w, C) of the same\n"
             "itemsize, h = len(range(oy, H, s)), w = len(range(ox, W, s)), C <= nch. Copies the first C\n"
             "channels of every s-th pixel of every s-th row from (oy, ox): image[oy::s, ox::s, :C].");

static PyObject *subsample(PyObject *self, PyObject *args)
{
    Py_buffer im, out;
    Py_ssize_t itemsize, H, W, nch, C, oy, ox, s;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*nnnnnnnnw*", &im, &itemsize, &H, &W, &nch, &C, &oy, &ox, &s, &out))
        return NULL;
    {
        const Py_ssize_t h = (s > 0 && oy >= 0 && oy < H) ? (H - 1 - oy) / s + 1 : 0;
        const Py_ssize_t w = (s > 0 && ox >= 0 && ox < W) ? (W - 1 - ox) / s + 1 : 0;
        if ((itemsize != 1 && itemsize != 2) || s < 1 || C < 1 || C > nch || h < 1 || w < 1 ||
            im.len != H * W * nch * itemsize || out.len != h * w * C * itemsize) {
            PyErr_Format(PyExc_ValueError,
                         "expected an (H, W, nch) image of itemsize 1 or 2 and an (h, w, C) output, got H %zd, W %zd, "
                         "nch %zd, C %zd, offset (%zd, %zd), stride %zd and %zd, %zd bytes",
                         H, W, nch, C, oy, ox, s, im.len, out.len);
            goto done;
        }
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 1) {
            const uint8_t *src = (const uint8_t *)im.buf;
            uint8_t *dst = (uint8_t *)out.buf;
            for (Py_ssize_t y = 0; y < h; y++) {
                const uint8_t *row = src + ((oy + y * s) * W + ox) * nch;
                for (Py_ssize_t x = 0; x < w; x++)
                    for (Py_ssize_t c = 0; c < C; c++)
                        *dst++ = row[x * s * nch + c];
            }
        } else {
            const uint16_t *src = (const uint16_t *)im.buf;
            uint16_t *dst = (uint16_t *)out.buf;
            for (Py_ssize_t y = 0; y < h; y++) {
                const uint16_t *row = src + ((oy + y * s) * W + ox) * nch;
                for (Py_ssize_t x = 0; x < w; x++)
                    for (Py_ssize_t c = 0; c < C; c++)
                        *dst++ = row[x * s * nch + c];
            }
        }
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&im);
    PyBuffer_Release(&out);
    return result;
}

static PyMethodDef methods[] = {
    {"pair_products", pair_products, METH_VARARGS, pair_products_doc},
    {"reduce_pairs", reduce_pairs, METH_VARARGS, reduce_pairs_doc},
    {"rne_vectors", rne_vectors, METH_VARARGS, rne_vectors_doc},
    {"subsample", subsample, METH_VARARGS, subsample_doc},
    {"partner_hist", partner_hist, METH_VARARGS, partner_hist_doc},
    {"observations", observations, METH_VARARGS, observations_doc},
    {"immerkaer", immerkaer, METH_VARARGS, immerkaer_doc},
    {"sampler_weights", sampler_weights, METH_VARARGS, sampler_weights_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "camoptics.radiometry.response._histc",
    "Counting kernels of the response calibration (see _stack.py).", -1,
    methods,
    NULL, NULL, NULL, NULL,
};

/* VERSION: the set of functions and signatures above; _stack.response_kernel ignores a build of
 * another version (a checkout updated without rebuilding the extension computes with numpy). */
PyMODINIT_FUNC PyInit__histc(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m && PyModule_AddIntConstant(m, "VERSION", 2) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
