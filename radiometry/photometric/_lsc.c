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
 * interleaved (P, 3) as the caller stores them. The GIL is released, so the caller runs disjoint
 * pixel ranges on threads.
 *
 * References: R. J. Woodham, "Photometric method for determining surface orientation from
 * multiple images", Optical Engineering 19(1), 1980 (the least-squares normal and albedo).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stddef.h>

#define TILE 2048

typedef struct {
    const float *A, *B, *w, *I;
    Py_ssize_t K, ld, p0, p1;
    float *n, *rho, *res;
} job;

static void solve(const job *jb)
{
    float b0[TILE], b1[TILE], b2[TILE], q[TILE];
    const float *A = jb->A, *I = jb->I;
    const Py_ssize_t K = jb->K, ld = jb->ld;
    for (Py_ssize_t s = jb->p0; s < jb->p1; s += TILE) {
        const Py_ssize_t m = jb->p1 - s < TILE ? jb->p1 - s : TILE;
        for (Py_ssize_t j = 0; j < m; j++)
            b0[j] = b1[j] = b2[j] = 0.0f;
        Py_ssize_t k = 0;
        for (; k + 4 <= K; k += 4) {
            const float *r0 = I + k * ld + s, *r1 = r0 + ld, *r2 = r1 + ld, *r3 = r2 + ld;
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
            const float *row = I + k * ld + s;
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
                const float *row = I + k * ld + s;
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
            float *o = jb->n + 3 * (s + j);
            if (r > 1e-12f) { /* false for NaN readings too: those pixels are dark */
                const float inv = 1.0f / r;
                o[0] = b0[j] * inv;
                o[1] = b1[j] * inv;
                o[2] = b2[j] * inv;
                jb->rho[s + j] = r;
                if (jb->res)
                    jb->res[s + j] = sqrtf(q[j] / (float)K);
            } else {
                o[0] = o[1] = o[2] = 0.0f;
                jb->rho[s + j] = 0.0f;
                if (jb->res)
                    jb->res[s + j] = 0.0f;
            }
        }
    }
}

PyDoc_STRVAR(ls_solve_doc,
             "ls_solve(A, B, w, I, K, p0, p1, normals, rho, res=None)\n\n"
             "Least squares for pixels p0..p1 of a C-contiguous float32 (K, P) stack I: A the 3 x K\n"
             "float32 pseudo-inverse, B the K x 3 float32 lights over the gains, w the K float32\n"
             "gains; normals (P x 3), rho (P) and res (P, or None: no residual pass) writable\n"
             "float32. Dark pixels (|b| <= 1e-12 or NaN) get zeros. Releases the GIL.");

static PyObject *ls_solve(PyObject *self, PyObject *args)
{
    Py_buffer A, B, w, I, n, rho, res = {0};
    Py_ssize_t K, p0, p1;
    PyObject *res_obj = Py_None, *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*y*y*nnnw*w*|O", &A, &B, &w, &I, &K, &p0, &p1, &n, &rho, &res_obj))
        return NULL;
    if (res_obj != Py_None && PyObject_GetBuffer(res_obj, &res, PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    {
        const Py_ssize_t f = (Py_ssize_t)sizeof(float);
        const Py_ssize_t P = K > 0 ? I.len / (K * f) : 0;
        if (K < 1 || A.len != 3 * K * f || B.len != 3 * K * f || w.len != K * f || I.len != K * P * f ||
            n.len != 3 * P * f || rho.len != P * f || (res.obj && res.len != P * f) || p0 < 0 || p1 > P ||
            p0 > p1) {
            PyErr_Format(PyExc_ValueError,
                         "expected K >= 1 lights, 3 x K A and K x 3 B, K gains, K x P readings, P x 3 normals, P "
                         "rho and residuals and 0 <= p0 <= p1 <= P, got K %zd and %zd, %zd, %zd, %zd, %zd, "
                         "%zd, %zd bytes, pixels %zd..%zd",
                         K, A.len, B.len, w.len, I.len, n.len, rho.len, res.len, p0, p1);
            goto done;
        }
        job jb = {(const float *)A.buf, (const float *)B.buf, (const float *)w.buf, (const float *)I.buf,
                  K, P, p0, p1, (float *)n.buf, (float *)rho.buf, res.obj ? (float *)res.buf : NULL};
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
