/* Least-squares photometric stereo in one pass over a float32 stack (see stereo.py).
 *
 * For each pixel p of a (K, P) stack I (one row per light), b = A I[:, p] with A the (3, K)
 * pseudo-inverse (lamp gains folded in), then rho = |b|, n = b / rho, and optionally the residual
 * sqrt(sum_k (w_k I_k - B_k . b)^2 / K) with B the (K, 3) light matrix over the gains.
 *
 * Why a kernel: a (3, K) x (K, P) product is a degenerate GEMM (three output rows) that
 * OpenBLAS runs far from the memory bandwidth (its packing and its thread pool dominate), and the
 * normalisation and residual are further passes over the data in numpy. Here the pixels go in
 * tiles of 2048: the three accumulators of a tile stay in L1, the K rows of the tile are read
 * once (four rows per sweep), the residual re-reads the tile from L2, and the normals are written
 * interleaved (P, 3) as the caller stores them. A mask's pixels come as an index array: each
 * tile's readings are gathered four rows at a time (mostly runs of neighbours in memory). The GIL is released, so the caller runs disjoint
 * pixel ranges on threads.
 *
 * References: R. J. Woodham, "Photometric method for determining surface orientation from
 * multiple images", Optical Engineering 19(1), 1980 (the least-squares normal and albedo).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#define TILE 2048

typedef struct {
    const float *A, *B, *w, *I;
    const int64_t *idx; /* NULL: pixel p is column p; else column idx[p] (a mask's pixels) */
    Py_ssize_t K, ld, p0, p1;
    float *n, *rho, *res;
} job;

/* Row k of the tile starting at pixel s (m pixels): a pointer into the stack, or, with an index,
 * the tile's readings gathered into buf. */
static inline const float *row_of(const job *jb, Py_ssize_t k, Py_ssize_t s, Py_ssize_t m, float *buf)
{
    const float *row = jb->I + k * jb->ld;
    if (!jb->idx)
        return row + s;
    const int64_t *ix = jb->idx + s;
    for (Py_ssize_t j = 0; j < m; j++)
        buf[j] = row[ix[j]];
    return buf;
}

static void solve(const job *jb)
{
    float b0[TILE], b1[TILE], b2[TILE], q[TILE], g[4][TILE];
    const float *A = jb->A;
    const Py_ssize_t K = jb->K;
    for (Py_ssize_t s = jb->p0; s < jb->p1; s += TILE) {
        const Py_ssize_t m = jb->p1 - s < TILE ? jb->p1 - s : TILE;
        for (Py_ssize_t j = 0; j < m; j++)
            b0[j] = b1[j] = b2[j] = 0.0f;
        Py_ssize_t k = 0;
        for (; k + 4 <= K; k += 4) {
            const float *r0 = row_of(jb, k, s, m, g[0]), *r1 = row_of(jb, k + 1, s, m, g[1]);
            const float *r2 = row_of(jb, k + 2, s, m, g[2]), *r3 = row_of(jb, k + 3, s, m, g[3]);
            const float a00 = A[k], a01 = A[k + 1], a02 = A[k + 2], a03 = A[k + 3];
            const float a10 = A[K + k], a11 = A[K + k + 1], a12 = A[K + k + 2], a13 = A[K + k + 3];
            const float a20 = A[2 * K + k], a21 = A[2 * K + k + 1], a22 = A[2 * K + k + 2],
                        a23 = A[2 * K + k + 3];
            for (Py_ssize_t j = 0; j < m; j++) {
                const float v0 = r0[j], v1 = r1[j], v2 = r2[j], v3 = r3[j];
                b0[j] += a00 * v0 + a01 * v1 + a02 * v2 + a03 * v3;
                b1[j] += a10 * v0 + a11 * v1 + a12 * v2 + a13 * v3;
                b2[j] += a20 * v0 + a21 * v1 + a22 * v2 + a23 * v3;
            }
        }
        for (; k < K; k++) {
            const float *row = row_of(jb, k, s, m, g[0]);
            const float a0 = A[k], a1 = A[K + k], a2 = A[2 * K + k];
            for (Py_ssize_t j = 0; j < m; j++) {
                const float v = row[j];
                b0[j] += a0 * v;
                b1[j] += a1 * v;
                b2[j] += a2 * v;
            }
        }
        if (jb->res) {
            for (Py_ssize_t j = 0; j < m; j++)
                q[j] = 0.0f;
            for (k = 0; k < K; k++) {
                const float *row = row_of(jb, k, s, m, g[0]);
                const float c0 = jb->B[3 * k], c1 = jb->B[3 * k + 1], c2 = jb->B[3 * k + 2];
                const float wk = jb->w[k];
                for (Py_ssize_t j = 0; j < m; j++) {
                    const float d = wk * row[j] - (c0 * b0[j] + c1 * b1[j] + c2 * b2[j]);
                    q[j] += d * d;
                }
            }
        }
        for (Py_ssize_t j = 0; j < m; j++) {
            const float r = sqrtf(b0[j] * b0[j] + b1[j] * b1[j] + b2[j] * b2[j]);
            const Py_ssize_t at = jb->idx ? (Py_ssize_t)jb->idx[s + j] : s + j;
            float *o = jb->n + 3 * at;
            if (r > 1e-12f) { /* false for NaN readings too: those pixels are dark */
                const float inv = 1.0f / r;
                o[0] = b0[j] * inv;
                o[1] = b1[j] * inv;
                o[2] = b2[j] * inv;
                jb->rho[at] = r;
                if (jb->res)
                    jb->res[at] = sqrtf(q[j] / (float)K);
            } else {
                o[0] = o[1] = o[2] = 0.0f;
                jb->rho[at] = 0.0f;
                if (jb->res)
                    jb->res[at] = 0.0f;
            }
        }
    }
}

PyDoc_STRVAR(ls_solve_doc,
             "ls_solve(A, B, w, I, K, p0, p1, normals, rho, res=None, idx=None)\n\n"
             "Least squares for pixels p0..p1 of a C-contiguous float32 (K, P) stack I (with idx,\n"
             "an int64 array of pixel indices in [0, P): for idx[p0..p1], written at those pixels): A the 3 x K\n"
             "float32 pseudo-inverse, B the K x 3 float32 lights over the gains, w the K float32\n"
             "gains; normals (P x 3), rho (P) and res (P, or None: no residual pass) writable\n"
             "float32. Dark pixels (|b| <= 1e-12 or NaN) get zeros. Releases the GIL.");

static PyObject *ls_solve(PyObject *self, PyObject *args)
{
    Py_buffer A, B, w, I, n, rho, res = {0}, idx = {0};
    Py_ssize_t K, p0, p1;
    PyObject *res_obj = Py_None, *idx_obj = Py_None, *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*nnnw*w*|OO", &A, &B, &w, &I, &K, &p0, &p1, &n, &rho, &res_obj,
                          &idx_obj))
        return NULL;
    if (res_obj != Py_None && PyObject_GetBuffer(res_obj, &res, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    if (idx_obj != Py_None && PyObject_GetBuffer(idx_obj, &idx, PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    {
        const Py_ssize_t f = (Py_ssize_t)sizeof(float);
        const Py_ssize_t P = K > 0 ? I.len / (K * f) : 0;
        const Py_ssize_t n_idx = idx.obj ? idx.len / (Py_ssize_t)sizeof(int64_t) : P;
        int bad = K < 1 || A.len != 3 * K * f || B.len != 3 * K * f || w.len != K * f || I.len != K * P * f ||
                  n.len != 3 * P * f || rho.len != P * f || (res.obj && res.len != P * f) || p0 < 0 ||
                  p1 > n_idx || p0 > p1 || (idx.obj && idx.len != n_idx * (Py_ssize_t)sizeof(int64_t));
        if (!bad && idx.obj) {
            const int64_t *ix = (const int64_t *)idx.buf;
            for (Py_ssize_t j = p0; j < p1 && !bad; j++)
                bad = ix[j] < 0 || ix[j] >= P;
        }
        if (bad) {
            PyErr_Format(PyExc_ValueError,
                         "expected K >= 1 lights, 3 x K A and K x 3 B, K gains, K x P readings, P x 3 normals, P "
                         "rho and residuals, int64 pixel indices in [0, P) and 0 <= p0 <= p1 <= their count, "
                         "got K %zd and %zd, %zd, %zd, %zd, %zd, %zd, %zd, %zd bytes, pixels %zd..%zd",
                         K, A.len, B.len, w.len, I.len, n.len, rho.len, res.len, idx.len, p0, p1);
            goto done;
        }
        job jb = {(const float *)A.buf, (const float *)B.buf, (const float *)w.buf, (const float *)I.buf,
                  idx.obj ? (const int64_t *)idx.buf : NULL, K, P, p0, p1, (float *)n.buf, (float *)rho.buf,
                  res.obj ? (float *)res.buf : NULL};
        Py_BEGIN_ALLOW_THREADS
        solve(&jb);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&A);
    PyBuffer_Release(&B);
    PyBuffer_Release(&w);
    PyBuffer_Release(&I);
    PyBuffer_Release(&n);
    PyBuffer_Release(&rho);
    if (res.obj)
        PyBuffer_Release(&res);
    if (idx.obj)
        PyBuffer_Release(&idx);
    return result;
}

static PyMethodDef methods[] = {
    {"ls_solve", ls_solve, METH_VARARGS, ls_solve_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "camoptics.radiometry.photometric._lsc",
    "Least-squares photometric stereo in one pass over a float32 stack (see stereo.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__lsc(void) { return PyModule_Create(&module); }
