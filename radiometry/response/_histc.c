/* Joint histograms of two 8-bit frames, every channel in one pass (see _stack.py clip_histograms).
 *
 * For interleaved 8-bit frames a and b of n pixels and C channels, and an optional 8-bit mask of
 * n pixels (0: the pixel does not count), adds 1 to out[c][a[i, c]][b[i, c]] for every counted
 * pixel i and channel c: out is a C x 256 x 256 int32 table. Its margins are both frames'
 * histograms and its rows the partner statistics of the clip-level detection.
 *
 * Why a kernel: OpenCV's calcHist makes one pass per channel (three over an RGB pair), and its
 * mask test costs a third more; here each pixel's 2C bytes are read once. The GIL is released.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdint.h>

static void count(const uint8_t *a, const uint8_t *b, const uint8_t *m, Py_ssize_t n, Py_ssize_t C, int32_t *out)
{
    const Py_ssize_t plane = 256 * 256;
    if (C == 3) { /* the common case, unrolled */
        int32_t *o0 = out, *o1 = out + plane, *o2 = out + 2 * plane;
        if (!m) {
            for (Py_ssize_t i = 0; i < n; i++) {
                const uint8_t *pa = a + 3 * i, *pb = b + 3 * i;
                o0[(pa[0] << 8) | pb[0]]++;
                o1[(pa[1] << 8) | pb[1]]++;
                o2[(pa[2] << 8) | pb[2]]++;
            }
            return;
        }
        for (Py_ssize_t i = 0; i < n; i++) {
            /* a masked-out pixel adds 0 (no branch to mispredict at the mask's edges) */
            const int32_t inc = m[i] != 0;
            const uint8_t *pa = a + 3 * i, *pb = b + 3 * i;
            o0[(pa[0] << 8) | pb[0]] += inc;
            o1[(pa[1] << 8) | pb[1]] += inc;
            o2[(pa[2] << 8) | pb[2]] += inc;
        }
        return;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        if (m && !m[i])
            continue;
        const uint8_t *pa = a + C * i, *pb = b + C * i;
        for (Py_ssize_t c = 0; c < C; c++)
            out[c * plane + ((pa[c] << 8) | pb[c])]++;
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

static PyMethodDef methods[] = {
    {"joint_hist", joint_hist, METH_VARARGS, joint_hist_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "camoptics.radiometry.response._histc",
    "Joint histograms of two 8-bit frames, every channel in one pass (see _stack.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__histc(void) { return PyModule_Create(&module); }
