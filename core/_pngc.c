/*
 * camoptics.core._pngc: PNG's scanline filters undone (PNG specification, 2nd edition, section
 * 9: "Filtering"), for core/png.py.
 *
 * Built by `pip install` (pyproject.toml, [[tool.setuptools.ext-modules]]) as an optional
 * extension; without it core/png.py returns None and the image is decoded by OpenCV (libpng).
 *
 * Why: decoding a 24-MP 8-bit grey PNG with libpng takes ~240 ms, about 95 ms of zlib's inflate
 * and 100+ ms of unfiltering; libdeflate inflates the same stream in 46 ms (core/png.py) and this
 * loop unfilters it in 50 ms. For one byte per pixel the Sub, Average and Paeth filters are a
 * chain through the byte on the left: it is kept in a register here (reading it back from the
 * row just written costs a store-to-load round trip a byte, measured 101 ms against 50 ms), and
 * the Paeth predictor is written without branches (on noisy images its choice is random).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* The Paeth predictor of the specification (section 9.4), as three conditional moves. */
static inline int paeth(int a, int b, int c)
{
    int p = b - c, q = a - c;
    int pa = abs(p), pb = abs(q), pc = abs(p + q);
    int r = pb <= pc ? b : c;
    int s = pa <= pb ? a : r;
    return pa <= pc ? s : r;
}

/* One scanline of one byte per pixel; prev is the reconstructed previous line (zeros for the
 * first). Returns 0, or -1 for an unknown filter type. */
static int unfilter_row1(int ft, const uint8_t *src, const uint8_t *prev, uint8_t *row, Py_ssize_t n)
{
    unsigned a = 0, c = 0;
    switch (ft) {
    case 0:
        memcpy(row, src, (size_t)n);
        return 0;
    case 1:
        for (Py_ssize_t i = 0; i < n; i++) {
            a = (uint8_t)(src[i] + a);
            row[i] = (uint8_t)a;
        }
        return 0;
    case 2:
        for (Py_ssize_t i = 0; i < n; i++)
            row[i] = (uint8_t)(src[i] + prev[i]);
        return 0;
    case 3:
        for (Py_ssize_t i = 0; i < n; i++) {
            a = (uint8_t)(src[i] + ((a + prev[i]) >> 1));
            row[i] = (uint8_t)a;
        }
        return 0;
    case 4:
        for (Py_ssize_t i = 0; i < n; i++) {
            int b = prev[i];
            a = (uint8_t)(src[i] + paeth((int)a, b, (int)c));
            c = (unsigned)b;
            row[i] = (uint8_t)a;
        }
        return 0;
    default:
        return -1;
    }
}

/* One scanline of bpp > 1 bytes per pixel: the byte on the left is bpp bytes back, so the chains
 * of the bpp channels overlap and reading it from the row is fine. */
static int unfilter_row(int ft, const uint8_t *src, const uint8_t *prev, uint8_t *row, Py_ssize_t n, int bpp)
{
    Py_ssize_t i;
    switch (ft) {
    case 0:
        memcpy(row, src, (size_t)n);
        return 0;
    case 1:
        for (i = 0; i < bpp && i < n; i++)
            row[i] = src[i];
        for (; i < n; i++)
            row[i] = (uint8_t)(src[i] + row[i - bpp]);
        return 0;
    case 2:
        for (i = 0; i < n; i++)
            row[i] = (uint8_t)(src[i] + prev[i]);
        return 0;
    case 3:
        for (i = 0; i < bpp && i < n; i++)
            row[i] = (uint8_t)(src[i] + (prev[i] >> 1));
        for (; i < n; i++)
            row[i] = (uint8_t)(src[i] + ((row[i - bpp] + prev[i]) >> 1));
        return 0;
    case 4:
        for (i = 0; i < bpp && i < n; i++)
            row[i] = (uint8_t)(src[i] + prev[i]); /* paeth(0, b, 0) == b */
        for (; i < n; i++)
            row[i] = (uint8_t)(src[i] + paeth(row[i - bpp], prev[i], prev[i - bpp]));
        return 0;
    default:
        return -1;
    }
}

PyDoc_STRVAR(unfilter_doc,
             "unfilter(raw, out, height, stride, bpp) -> int\n\n"
             "Undo the scanline filters of an inflated PNG image. raw: height x (1 + stride) bytes\n"
             "(each line's filter type, then its bytes); out: writable height x stride bytes;\n"
             "bpp: bytes per pixel (1 to 8). Returns -1, or the first line whose filter type is\n"
             "not 0-4. Releases the GIL.");

static PyObject *unfilter(PyObject *self, PyObject *args)
{
    Py_buffer raw, out;
    Py_ssize_t height, stride;
    int bpp;
    PyObject *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*w*nni", &raw, &out, &height, &stride, &bpp))
        return NULL;
    if (height < 0 || stride < 1 || bpp < 1 || bpp > 8 || raw.len != height * (stride + 1) ||
        out.len != height * stride) {
        PyErr_Format(PyExc_ValueError,
                     "expected height x (1 + stride) filtered bytes and height x stride output bytes, bpp 1-8; "
                     "got %zd and %zd bytes for height %zd, stride %zd, bpp %d",
                     raw.len, out.len, height, stride, bpp);
        goto done;
    }
    {
        Py_ssize_t bad = -1;
        uint8_t *zero = (uint8_t *)calloc((size_t)stride, 1);
        if (!zero) {
            PyErr_NoMemory();
            goto done;
        }
        const uint8_t *src = (const uint8_t *)raw.buf;
        uint8_t *dst = (uint8_t *)out.buf;
        Py_BEGIN_ALLOW_THREADS
        const uint8_t *prev = zero;
        for (Py_ssize_t y = 0; y < height; y++) {
            const uint8_t *line = src + y * (stride + 1);
            uint8_t *row = dst + y * stride;
            int status = bpp == 1 ? unfilter_row1(line[0], line + 1, prev, row, stride)
                                  : unfilter_row(line[0], line + 1, prev, row, stride, bpp);
            if (status) {
                bad = y;
                break;
            }
            prev = row;
        }
        Py_END_ALLOW_THREADS
        free(zero);
        result = PyLong_FromSsize_t(bad);
    }
done:
    PyBuffer_Release(&raw);
    PyBuffer_Release(&out);
    return result;
}

static PyMethodDef methods[] = {
    {"unfilter", unfilter, METH_VARARGS, unfilter_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "camoptics.core._pngc", "PNG scanline unfiltering (see core/png.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__pngc(void) { return PyModule_Create(&module); }
