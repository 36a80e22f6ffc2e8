/* Histograms for the response calibration (see _stack.py): the joint histograms of two 8-bit
 * frames, every channel in one pass (clip_histograms), the value-stratified sampler's
 * inclusion weights (sample_pixels), and the pair products of Debevec's reduced normal
 * equations (debevec1997.reduced_normal_equations: a weighted 2-D histogram of level pairs).
 *
 * For interleaved 8-bit frames a and b of n pixels and C channels, and an optional 8-bit mask of
 * n pixels (0: the pixel does not count), adds 1 to out[c][a[i, c]][b[i, c]] for every counted
 * pixel i and channel c: out is a C x 256 x 256 int32 table. Its margins are both frames'
 * histograms and its rows the partner statistics of the clip-level detection.
 *
 * Why a kernel: OpenCV's calcHist makes one pass per channel (three over an RGB pair), and its
 * mask test costs a third more; here each pixel's 2C bytes are read once. The sampler's weights
 * are two passes over the candidates' levels instead of numpy's six over int64 copies. The GIL
 * is released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdint.h>

static void count(const uint8_t *a, const uint8_t *b, const uint8_t *m, Py_ssize_t n, Py_ssize_t C, int32_t *out)
{
    const Py_ssize_t plane = 256 * 256;
    /* one channel at a time: its 256 KB table stays in L2 (all three at once spill to L3, and
     * the increments then wait on it); the frames are read sequentially, C bytes apart */
    for (Py_ssize_t c = 0; c < C; c++) {
        int32_t *oc = out + c * plane;
        const uint8_t *pa = a + c, *pb = b + c;
        if (!m) {
            for (Py_ssize_t i = 0; i < n; i++)
                oc[(pa[C * i] << 8) | pb[C * i]]++;
        } else {
            for (Py_ssize_t i = 0; i < n; i++)
                oc[(pa[C * i] << 8) | pb[C * i]] += m[i] != 0; /* no branch at the mask's edges */
        }
    }
}

PyDoc_STRVAR(joint_hist_doc,
             "joint_hist(a, b, mask, channels, out)\n\n"
             "Add the joint histogram of interleaved uint8 frames a and b (n x channels bytes each)\n"
             "to out (writable int32, channels x 256 x 256): out[c, a[i, c], b[i, c]] += 1 for every\n"
             "pixel i with mask[i] != 0 (mask: n uint8 bytes, or None for every pixel). Releases the GIL.");

static PyObject *joint_hist(PyObject *self, PyObject *args)
{
    Py_buffer a, b, out, m = {0};
    PyObject *m_obj = Py_None, *result = NULL;
    Py_ssize_t C;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*Onw*", &a, &b, &m_obj, &C, &out))
        return NULL;
    if (m_obj != Py_None && PyObject_GetBuffer(m_obj, &m, PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    {
        const Py_ssize_t n = C > 0 ? a.len / C : 0;
        if (C < 1 || a.len != b.len || a.len != n * C || (m.obj && m.len != n) ||
            out.len != C * 256 * 256 * (Py_ssize_t)sizeof(int32_t)) {
            PyErr_Format(PyExc_ValueError,
                         "expected two frames of n x %zd bytes, a mask of n bytes or None and a %zd x 256 x 256 "
                         "int32 table, got %zd and %zd bytes, a mask of %zd and a table of %zd bytes",
                         C, C, a.len, b.len, m.obj ? m.len : (Py_ssize_t)-1, out.len);
            goto done;
        }
        const uint8_t *pa = (const uint8_t *)a.buf, *pb = (const uint8_t *)b.buf;
        const uint8_t *pm = m.obj ? (const uint8_t *)m.buf : NULL;
        int32_t *po = (int32_t *)out.buf;
        Py_BEGIN_ALLOW_THREADS
        count(pa, pb, pm, n, C, po);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&a);
    PyBuffer_Release(&b);
    PyBuffer_Release(&out);
    if (m.obj)
        PyBuffer_Release(&m);
    return result;
}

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

/* p[k] = max over exposures j where candidate k is observed of 1 / max(1, count of observed
 * candidates of exposure j in k's value bin); bin_of[level] = level * n_bins / L, clamped to
 * the last bin (a level of L or more, which the caller never passes, cannot index past the
 * counts), looked up rather than divided (a 64-bit division per sample cost more than the rest). */
#define WEIGHTS(NAME, T)                                                                                       \
    static void NAME(const T *lev, const uint8_t *obs, const int64_t *cand, Py_ssize_t P, Py_ssize_t n,        \
                     Py_ssize_t C, Py_ssize_t c, Py_ssize_t m, Py_ssize_t n_bins,                             \
                     int64_t *counts, double *p, int64_t *part, double *inv, const int32_t *bin_of,           \
                     int32_t *code)                                                                            \
    {                                                                                                          \
        for (Py_ssize_t k = 0; k < m; k++)                                                                     \
            p[k] = 0.0;                                                                                        \
        for (Py_ssize_t j = 0; j < P; j++) {                                                                   \
            const uint8_t *oj = obs + j * n;                                                                   \
            const T *lj = lev + j * n * C + c;                                                                 \
            /* each candidate's bin in this exposure, bin n_bins for a non-observation (its count      \
             * is not used, its weight is 0): found once, then read by both passes below */            \
            for (Py_ssize_t k = 0; k < m; k++) {                                                               \
                const Py_ssize_t i = (Py_ssize_t)cand[k];                                                      \
                const int32_t bk = bin_of[lj[i * C]], keep = -(int32_t)(oj[i] != 0); /* no branch */            \
                code[k] = (bk & keep) | ((int32_t)n_bins & ~keep);                                             \
            }                                                                                                  \
            /* four partial counts, by candidate k mod 4: neighbours share a bin, and one counter      \
             * would make each increment wait for the previous one */                                          \
            for (Py_ssize_t e = 0; e < 4 * (n_bins + 1); e++)                                                  \
                part[e] = 0;                                                                                   \
            Py_ssize_t k = 0;                                                                                  \
            for (; k + 3 < m; k += 4) {                                                                        \
                part[code[k]]++;                                                                               \
                part[(n_bins + 1) + code[k + 1]]++;                                                            \
                part[2 * (n_bins + 1) + code[k + 2]]++;                                                        \
                part[3 * (n_bins + 1) + code[k + 3]]++;                                                        \
            }                                                                                                  \
            for (; k < m; k++)                                                                                 \
                part[code[k]]++;                                                                               \
            int64_t *cj = counts + j * n_bins;                                                                 \
            for (Py_ssize_t b = 0; b < n_bins; b++) {                                                          \
                cj[b] = part[b] + part[(n_bins + 1) + b] + part[2 * (n_bins + 1) + b] +                        \
                        part[3 * (n_bins + 1) + b];                                                            \
                inv[b] = 1.0 / (double)(cj[b] > 1 ? cj[b] : 1);                                                \
            }                                                                                                  \
            inv[n_bins] = 0.0;                                                                                 \
            for (k = 0; k < m; k++) { /* no branch: the max of two doubles */                                  \
                const double t = inv[code[k]];                                                                 \
                p[k] = t > p[k] ? t : p[k];                                                                    \
            }                                                                                                  \
        }                                                                                                      \
    }
WEIGHTS(weights8, uint8_t)
WEIGHTS(weights16, uint16_t)
#undef WEIGHTS

PyDoc_STRVAR(sampler_weights_doc,
             "sampler_weights(levels, itemsize, obs, cand, P, n, C, c, n_bins, L, counts, p)\n\n"
             "levels: a (P, n, C) C-contiguous uint8 (itemsize 1) or uint16 (2) buffer; obs: (P, n) bool;\n"
             "cand: m int64 pixel indices in [0, n); counts: writable zeroed int64 (P x n_bins); p: writable\n"
             "float64 (m). Fills counts with the observed candidates per exposure and value bin\n"
             "(level * n_bins // L) of channel c, and p[k] with the largest 1 / max(1, count) over the\n"
             "exposures where candidate k is observed (0 where none). Releases the GIL.");

static PyObject *sampler_weights(PyObject *self, PyObject *args)
{
    Py_buffer lev, obs, cand, counts, p;
    Py_ssize_t itemsize, P, n, C, c, n_bins, L;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*ny*y*nnnnnnw*w*", &lev, &itemsize, &obs, &cand, &P, &n, &C, &c, &n_bins, &L,
                          &counts, &p))
        return NULL;
    {
        const Py_ssize_t m = cand.len / (Py_ssize_t)sizeof(int64_t);
        int bad = (itemsize != 1 && itemsize != 2) || P < 1 || n < 0 || C < 1 || c < 0 || c >= C || n_bins < 1 ||
                  L < 1 || lev.len != P * n * C * itemsize || obs.len != P * n ||
                  cand.len != m * (Py_ssize_t)sizeof(int64_t) ||
                  counts.len != P * n_bins * (Py_ssize_t)sizeof(int64_t) || p.len != m * (Py_ssize_t)sizeof(double);
        const int64_t *ck = (const int64_t *)cand.buf;
        for (Py_ssize_t k = 0; k < m && !bad; k++)
            bad = ck[k] < 0 || ck[k] >= n;
        if (bad) {
            PyErr_Format(PyExc_ValueError,
                         "expected (P, n, C) levels of itemsize 1 or 2, a (P, n) mask, candidate indices "
                         "in [0, n), P x n_bins int64 counts and one float64 per candidate, got P %zd, n %zd, "
                         "C %zd, c %zd, itemsize %zd, n_bins %zd, L %zd and %zd, %zd, %zd, %zd, %zd bytes",
                         P, n, C, c, itemsize, n_bins, L, lev.len, obs.len, cand.len, counts.len, p.len);
            goto done;
        }
        const Py_ssize_t n_codes = itemsize == 1 ? 256 : 65536;
        int64_t *part = (int64_t *)PyMem_RawMalloc((size_t)(4 * (n_bins + 1)) * sizeof(int64_t));
        double *inv = (double *)PyMem_RawMalloc((size_t)(n_bins + 1) * sizeof(double));
        int32_t *bin_of = (int32_t *)PyMem_RawMalloc((size_t)n_codes * sizeof(int32_t));
        int32_t *code = (int32_t *)PyMem_RawMalloc((size_t)(m > 0 ? m : 1) * sizeof(int32_t));
        if (!part || !inv || !bin_of || !code) {
            PyMem_RawFree(part);
            PyMem_RawFree(inv);
            PyMem_RawFree(bin_of);
            PyMem_RawFree(code);
            PyErr_NoMemory();
            goto done;
        }
        for (Py_ssize_t v = 0; v < n_codes; v++) {
            const Py_ssize_t b = v * n_bins / L;
            bin_of[v] = (int32_t)(b < n_bins ? b : n_bins - 1);
        }
        Py_BEGIN_ALLOW_THREADS
        if (itemsize == 1)
            weights8((const uint8_t *)lev.buf, (const uint8_t *)obs.buf, ck, P, n, C, c, m, n_bins,
                     (int64_t *)counts.buf, (double *)p.buf, part, inv, bin_of, code);
        else
            weights16((const uint16_t *)lev.buf, (const uint8_t *)obs.buf, ck, P, n, C, c, m, n_bins,
                      (int64_t *)counts.buf, (double *)p.buf, part, inv, bin_of, code);
        Py_END_ALLOW_THREADS
        PyMem_RawFree(part);
        PyMem_RawFree(inv);
        PyMem_RawFree(bin_of);
        PyMem_RawFree(code);
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&lev);
    PyBuffer_Release(&obs);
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

static PyMethodDef methods[] = {
    {"pair_products", pair_products, METH_VARARGS, pair_products_doc},
    {"reduce_pairs", reduce_pairs, METH_VARARGS, reduce_pairs_doc},
    {"joint_hist", joint_hist, METH_VARARGS, joint_hist_doc},
    {"partner_hist", partner_hist, METH_VARARGS, partner_hist_doc},
    {"sampler_weights", sampler_weights, METH_VARARGS, sampler_weights_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "camoptics.radiometry.response._histc",
    "Histograms for the response calibration: joint frame histograms, sampler weights (see _stack.py).", -1,
    methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__histc(void) { return PyModule_Create(&module); }
