/*
 * camoptics.calibration._distc: the exact inverse of OpenCV's radial-tangential distortion, for
 * calibration/distortion.py (distorted_to_rays and pixels_to_rays, the pinhole models).
 *
 * Built by `pip install` (pyproject.toml, [[tool.setuptools.ext-modules]]) as an optional
 * extension; without it distortion.py runs the same iteration in numpy (_pinhole_inverse_numpy),
 * and tests/calibration/test_distortion_kernel.py checks that both give the same rays and flags.
 *
 * The iteration (invert_point) is the numpy one, point by point: Newton's method on the 2x2
 * analytic Jacobian of cv::projectPoints' model (k1..k6, p1, p2, s1..s4), halving a step (up to
 * 8 times) where the residual grew, stopping when the squared residual is below
 * (1e-15 max(1, |q|))^2 or after 50 steps, then the final test (residual <= 1e-12 max(1, |q|),
 * |x| <= r_max). The expressions are written in the numpy code's order of operations.
 *
 * Where the time went, and what this file does about it (OpenCV's left camera, every pixel of
 * 640x480, CPU time on this project's 2-core machine; cv2.undistortPoints takes 22 ms):
 * - numpy: 7 passes of ~40 temporaries of n doubles (0.17 s); its allocations of 2.5 MB arrays
 *   were fresh pages at every call.
 * - point by point in C from the target: 26 ms. A point needs 3-5 Newton steps (mean 3.2), each
 *   a dependency chain of ~80 cycles, and the data-dependent loop ends mispredict, so the CPU
 *   cannot overlap points.
 * - from a coarse grid's bilinear guess (grid_build: exact solutions at one node per 32 points,
 *   guesses within 4e-5), two plain Newton steps reach the tolerance; done BLOCK points in lock
 *   step without branches (invert_block) the chains overlap and the stages vectorise: 10.5 ms.
 *   A point that has not converged after the two steps is solved from its target as above.
 * - the camera matrix and the valid-region test (distortion.ValidAngles.contains) are applied
 *   here as well, so the caller makes no array of the input's size but the result.
 * The GIL is released, so the caller runs blocks on several threads.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define NEWTON_MAX_ITER 50
#define NEWTON_TOL 1e-15
#define FINAL_TOL 1e-12
#define MAX_HALVINGS 8

typedef struct {
    double k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4;
    int rational, prism;
} coeffs;

#if defined(__GNUC__) || defined(__clang__)
#define ALWAYS_INLINE inline __attribute__((always_inline))
#elif defined(_MSC_VER)
#define ALWAYS_INLINE __forceinline
#else
#define ALWAYS_INLINE inline
#endif

/* x'' and y'' of cv::projectPoints (before the tilt) at (x, y), and the Jacobian when j != NULL.
 * Mirrors distortion._rt_map term by term. `rational` and `prism` are constants where the
 * block code calls it, so each of its four copies has no branch on them. */
static ALWAYS_INLINE void rt_map_k(const coeffs *c, const int rational, const int prism, double x, double y,
                                   double *fx, double *fy, double *j)
{
    double x2 = x * x, y2 = y * y, xy = x * y;
    double r2 = x2 + y2;
    double num = 1.0 + r2 * (c->k1 + r2 * (c->k2 + r2 * c->k3));
    double den = 1.0, rad = num;
    if (rational) {
        den = 1.0 + r2 * (c->k4 + r2 * (c->k5 + r2 * c->k6));
        rad = num / den;
    }
    double xd = x * rad + 2.0 * c->p1 * xy + c->p2 * (r2 + 2.0 * x2);
    double yd = y * rad + c->p1 * (r2 + 2.0 * y2) + 2.0 * c->p2 * xy;
    if (prism) {
        double r4 = r2 * r2;
        xd = xd + c->s1 * r2 + c->s2 * r4;
        yd = yd + c->s3 * r2 + c->s4 * r4;
    }
    *fx = xd;
    *fy = yd;
    if (!j)
        return;
    double dnum = c->k1 + r2 * (2.0 * c->k2 + 3.0 * c->k3 * r2);
    double drad = dnum;
    if (rational) {
        double dden = c->k4 + r2 * (2.0 * c->k5 + 3.0 * c->k6 * r2);
        drad = (dnum - rad * dden) / den;
    }
    double t = 2.0 * drad;
    double cross = t * xy + 2.0 * (c->p1 * x + c->p2 * y);
    double j00 = rad + t * x2 + 2.0 * c->p1 * y + 6.0 * c->p2 * x;
    double j11 = rad + t * y2 + 6.0 * c->p1 * y + 2.0 * c->p2 * x;
    double j01 = cross, j10 = cross;
    if (prism) {
        double sx = 2.0 * (c->s1 + 2.0 * c->s2 * r2);
        double sy = 2.0 * (c->s3 + 2.0 * c->s4 * r2);
        j00 = j00 + x * sx;
        j01 = j01 + y * sx;
        j10 = j10 + x * sy;
        j11 = j11 + y * sy;
    }
    j[0] = j00;
    j[1] = j01;
    j[2] = j10;
    j[3] = j11;
}

static inline void rt_map(const coeffs *c, double x, double y, double *fx, double *fy, double *j)
{
    rt_map_k(c, c->rational, c->prism, x, y, fx, fy, j);
}

/* One point: Newton from (x0, y0) towards the target (tx, ty); the solution (x, y) and whether
 * it passes the final test. The residual of the last iterate is the final test's residual (the
 * loop ends on an evaluation at (x, y)), so it is not evaluated again. */
static inline int invert_point(const coeffs *c, double tx, double ty, double x0, double y0, double r_max2,
                               double *ox, double *oy)
{
    if (!(isfinite(tx) && isfinite(ty))) {
        *ox = 0.0;
        *oy = 0.0;
        return 0;
    }
    double x = x0, y = y0;
    double t2 = tx * tx + ty * ty;
    t2 = t2 > 1.0 ? t2 : 1.0;
    double tol2 = NEWTON_TOL * NEWTON_TOL * t2;
    double fx, fy, J[4];
    rt_map(c, x, y, &fx, &fy, J);
    double ex = fx - tx, ey = fy - ty;
    double err = ex * ex + ey * ey;
    for (int it = 0; it < NEWTON_MAX_ITER; it++) {
        if (!(err > tol2))
            break;
        double det = J[0] * J[3] - J[1] * J[2];
        if (!(fabs(det) > 1e-300))
            det = 1e-300;
        double sx = (J[3] * ex - J[1] * ey) / det;
        double sy = (-J[2] * ex + J[0] * ey) / det;
        double nx = x - sx, ny = y - sy;
        rt_map(c, nx, ny, &fx, &fy, J);
        double nex = fx - tx, ney = fy - ty;
        double nerr = nex * nex + ney * ney;
        double step = 1.0;
        /* halve the step where the residual grew (stay on the near branch); the last trial is
         * kept even if it is still worse, as in the numpy code */
        for (int h = 0; h < MAX_HALVINGS && !(nerr < err); h++) {
            step *= 0.5;
            nx = x - step * sx;
            ny = y - step * sy;
            rt_map(c, nx, ny, &fx, &fy, J);
            nex = fx - tx;
            ney = fy - ty;
            nerr = nex * nex + ney * ney;
        }
        x = nx;
        y = ny;
        ex = nex;
        ey = ney;
        err = nerr;
    }
    *ox = x;
    *oy = y;
    return err <= FINAL_TOL * FINAL_TOL * t2 && x * x + y * y <= r_max2;
}

/* One call's work: where the targets come from (distorted normalised points, or pixels and the
 * camera matrix), the valid region's boundary, and where the results go. */
typedef struct {
    coeffs c;
    const double *pts; /* n x 2 */
    Py_ssize_t n;
    int pixels;                    /* pts are pixels: target = K^-1 pts */
    double fx, skew, cx, fy, cy;   /* K, when pixels */
    double r_max2;                 /* largest |x|^2 of a solution */
    const double *psi, *rho;       /* m boundary points (polar, sorted by psi, wrapped), or NULL */
    Py_ssize_t m;
    double r_in2;                  /* min(rho)^2: inside this circle no polar test is needed */
    double *rays;                  /* n x 3 */
    uint8_t *ok;                   /* n */
} job;

/* The distorted normalised target of (u, v): distortion.pixels_to_distorted's arithmetic for
 * pixels (so the kernel's targets are the fallback's to the bit). */
static inline void target_uv(const job *jb, double u, double v, double *tx, double *ty)
{
    if (jb->pixels) {
        double y = (v - jb->cy) / jb->fy;
        *tx = (u - jb->cx - jb->skew * y) / jb->fx;
        *ty = y;
    } else {
        *tx = u;
        *ty = v;
    }
}

static inline void target_of(const job *jb, Py_ssize_t i, double *tx, double *ty)
{
    target_uv(jb, jb->pts[2 * i], jb->pts[2 * i + 1], tx, ty);
}

/* distortion.ValidAngles.contains for one point: strictly inside the boundary curve, by linear
 * interpolation of its radius in azimuth (numpy.interp's formula). */
static inline int inside(const job *jb, double tx, double ty)
{
    if (!jb->psi)
        return 1;
    double r2 = tx * tx + ty * ty;
    if (r2 < jb->r_in2)
        return 1;
    if (!isfinite(r2))
        return 0;
    double psi = atan2(ty, tx), limit;
    const double *xp = jb->psi, *fp = jb->rho;
    Py_ssize_t m = jb->m;
    if (psi <= xp[0]) {
        limit = fp[0];
    } else if (psi >= xp[m - 1]) {
        limit = fp[m - 1];
    } else {
        Py_ssize_t lo = 0, hi = m - 1; /* xp[lo] <= psi < xp[hi] */
        while (hi - lo > 1) {
            Py_ssize_t mid = (lo + hi) / 2;
            if (xp[mid] <= psi)
                lo = mid;
            else
                hi = mid;
        }
        double slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo]);
        limit = slope * (psi - xp[lo]) + fp[lo];
    }
    return hypot(tx, ty) < limit;
}

/* The result of point i: its unit ray, or NaN where it did not converge or is outside the valid
 * region. */
static inline void finish(const job *jb, Py_ssize_t i, double tx, double ty, double x, double y, int converged)
{
    double *out = jb->rays + 3 * i;
    int good = converged && inside(jb, tx, ty);
    jb->ok[i] = (uint8_t)good;
    if (!good) {
        out[0] = out[1] = out[2] = NAN;
        return;
    }
    double norm = sqrt(x * x + y * y + 1.0);
    out[0] = x / norm;
    out[1] = y / norm;
    out[2] = 1.0 / norm;
}

/* The starting points. From the target itself (the numpy code's start) a point needs 3-5 Newton
 * steps; from a bilinear interpolation of exact solutions on a coarse grid over the block's
 * targets it needs 2 (the guess is within ~4e-5 of the root on OpenCV's left camera, and Newton
 * squares that). A grid node that did not converge disables its four cells; a point that fails
 * the test after two steps from its guess is rerun from its target, so its flag is that of the
 * plain iteration. Within the valid region the map is one-to-one, so both starts reach the same
 * root (to rounding). */
typedef struct {
    double x0, y0, ihx, ihy; /* the first node and 1 / spacing, normalised units */
    Py_ssize_t gx, gy;       /* nodes per row and per column */
    double *sol;             /* gy x gx x 2 solutions; NaN where the node did not converge */
} grid;

#define GRID_MIN_POINTS 256 /* fewer points than this: no grid */
#define POINTS_PER_NODE 32  /* the grid costs ~1/20 of the block's work */
#define GRID_MAX_SIDE 256

/* Build the grid over the bounding box of the finite targets; returns 0 (no grid) when the block
 * is small, empty or the allocation fails (every point then starts at its target). */
static int grid_build(grid *g, const job *jb)
{
    g->sol = NULL;
    if (jb->n < GRID_MIN_POINTS)
        return 0;
    /* the box of the finite input points, then of its four corners' targets (K^-1 is affine) */
    double ulo = INFINITY, uhi = -INFINITY, vlo = INFINITY, vhi = -INFINITY;
    for (Py_ssize_t i = 0; i < jb->n; i++) {
        double u = jb->pts[2 * i], v = jb->pts[2 * i + 1];
        if (isfinite(u) && isfinite(v)) {
            ulo = u < ulo ? u : ulo;
            uhi = u > uhi ? u : uhi;
            vlo = v < vlo ? v : vlo;
            vhi = v > vhi ? v : vhi;
        }
    }
    if (!(ulo <= uhi && vlo <= vhi))
        return 0;
    double xlo = INFINITY, xhi = -INFINITY, ylo = INFINITY, yhi = -INFINITY;
    for (int corner = 0; corner < 4; corner++) {
        double x, y;
        target_uv(jb, corner & 1 ? uhi : ulo, corner & 2 ? vhi : vlo, &x, &y);
        xlo = x < xlo ? x : xlo;
        xhi = x > xhi ? x : xhi;
        ylo = y < ylo ? y : ylo;
        yhi = y > yhi ? y : yhi;
    }
    if (!(isfinite(xlo) && isfinite(xhi) && isfinite(ylo) && isfinite(yhi)))
        return 0;
    double wx = xhi - xlo, wy = yhi - ylo, area = wx * wy;
    double h = sqrt((area > 1e-300 ? area : 1e-300) / (double)(jb->n / POINTS_PER_NODE));
    if (!(h > 0.0) || !isfinite(h))
        return 0;
    double sx = ceil(wx / h) + 1.0, sy = ceil(wy / h) + 1.0;
    Py_ssize_t gx = sx < 2.0 ? 2 : sx > GRID_MAX_SIDE ? GRID_MAX_SIDE : (Py_ssize_t)sx;
    Py_ssize_t gy = sy < 2.0 ? 2 : sy > GRID_MAX_SIDE ? GRID_MAX_SIDE : (Py_ssize_t)sy;
    g->sol = (double *)malloc(sizeof(double) * 2 * (size_t)(gx * gy));
    if (!g->sol)
        return 0;
    double hx = wx > 0.0 ? wx / (double)(gx - 1) : 1.0, hy = wy > 0.0 ? wy / (double)(gy - 1) : 1.0;
    g->x0 = xlo;
    g->y0 = ylo;
    g->ihx = 1.0 / hx;
    g->ihy = 1.0 / hy;
    g->gx = gx;
    g->gy = gy;
    for (Py_ssize_t j = 0; j < gy; j++) {
        double ty = ylo + (double)j * hy;
        for (Py_ssize_t i = 0; i < gx; i++) {
            double tx = xlo + (double)i * hx, *s = &g->sol[2 * (j * gx + i)];
            if (!invert_point(&jb->c, tx, ty, tx, ty, jb->r_max2, &s[0], &s[1]))
                s[0] = s[1] = NAN; /* spreads to the guesses of its four cells */
        }
    }
    return 1;
}

/* The bilinear guess at (tx, ty): NaN when the point is outside the grid or a corner of its cell
 * did not converge (the two Newton steps then keep it NaN, and the point takes the slow path).
 * No branch: the clamped cell is read either way. */
static inline void grid_guess(const grid *g, double tx, double ty, double *x0, double *y0)
{
    double u = (tx - g->x0) * g->ihx, v = (ty - g->y0) * g->ihy;
    int in = u >= 0.0 && v >= 0.0 && u <= (double)(g->gx - 1) && v <= (double)(g->gy - 1);
    u = in ? u : 0.0;
    v = in ? v : 0.0;
    Py_ssize_t i = (Py_ssize_t)u, j = (Py_ssize_t)v;
    i = i > g->gx - 2 ? g->gx - 2 : i;
    j = j > g->gy - 2 ? g->gy - 2 : j;
    const double *s00 = &g->sol[2 * (j * g->gx + i)], *s10 = s00 + 2 * g->gx;
    double a = u - (double)i, b = v - (double)j;
    double w00 = (1.0 - a) * (1.0 - b), w01 = a * (1.0 - b), w10 = (1.0 - a) * b, w11 = a * b;
    double nan_if_out = in ? 0.0 : NAN;
    *x0 = w00 * s00[0] + w01 * s00[2] + w10 * s10[0] + w11 * s10[2] + nan_if_out;
    *y0 = w00 * s00[1] + w01 * s00[3] + w10 * s10[1] + w11 * s10[3] + nan_if_out;
}

static void grid_free(grid *g) { free(g->sol); }

/* The fast path, BLOCK points in lock step: the grid's guess, two plain Newton steps, the
 * residual. Branch-free over the block, so the points' dependency chains overlap (one point's
 * Newton step is a chain of ~80 cycles that a point-by-point loop cannot hide; measured 26 ms
 * point by point against 10.5 ms in blocks for 640x480) and the compiler vectorises the stages.
 * A point whose guess is missing, or whose residual after the two steps is above the
 * tolerance, or beyond r_max, takes invert_point from its target. */
#define BLOCK 8

static ALWAYS_INLINE void invert_block_k(const job *jb, const int rational, const int prism, const grid *g,
                                          Py_ssize_t i0, int m)
{
    const coeffs *c = &jb->c;
    double tx[BLOCK], ty[BLOCK], x[BLOCK], y[BLOCK];
    int done[BLOCK];
    for (int k = 0; k < BLOCK; k++) {
        target_of(jb, i0 + (k < m ? k : m - 1), &tx[k], &ty[k]); /* a short block repeats its last point */
        grid_guess(g, tx[k], ty[k], &x[k], &y[k]);
    }
    for (int step = 0; step < 2; step++) {
        for (int k = 0; k < BLOCK; k++) {
            double fx, fy, J[4];
            rt_map_k(c, rational, prism, x[k], y[k], &fx, &fy, J);
            double ex = fx - tx[k], ey = fy - ty[k];
            double det = J[0] * J[3] - J[1] * J[2];
            det = fabs(det) > 1e-300 ? det : 1e-300;
            x[k] -= (J[3] * ex - J[1] * ey) / det;
            y[k] -= (-J[2] * ex + J[0] * ey) / det;
        }
    }
    for (int k = 0; k < BLOCK; k++) {
        double fx, fy;
        rt_map_k(c, rational, prism, x[k], y[k], &fx, &fy, NULL);
        double ex = fx - tx[k], ey = fy - ty[k], t2 = tx[k] * tx[k] + ty[k] * ty[k];
        t2 = t2 > 1.0 ? t2 : 1.0;
        done[k] = (ex * ex + ey * ey <= NEWTON_TOL * NEWTON_TOL * t2) & (x[k] * x[k] + y[k] * y[k] <= jb->r_max2);
    }
    for (int k = 0; k < m; k++) {
        int converged = 1;
        if (!done[k]) /* NaN guesses and residuals compare false */
            converged = invert_point(c, tx[k], ty[k], tx[k], ty[k], jb->r_max2, &x[k], &y[k]);
        finish(jb, i0 + k, tx[k], ty[k], x[k], y[k], converged);
    }
}

static ALWAYS_INLINE void invert_block(const job *jb, const grid *g, Py_ssize_t i0, int m)
{
    if (jb->c.rational && jb->c.prism)
        invert_block_k(jb, 1, 1, g, i0, m);
    else if (jb->c.rational)
        invert_block_k(jb, 1, 0, g, i0, m);
    else if (jb->c.prism)
        invert_block_k(jb, 0, 1, g, i0, m);
    else
        invert_block_k(jb, 0, 0, g, i0, m);
}

/* Every point: in blocks on the fast path when the grid was built, else one by one. With GCC on
 * x86-64 a second copy for AVX2 (4 doubles a vector, not SSE2's 2) is chosen at load time when
 * the CPU has it; without FMA, so the arithmetic stays the numpy code's. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
__attribute__((target_clones("avx2", "default")))
#endif
static void invert_all(const job *jb, int use_grid)
{
    grid g;
    if (use_grid && grid_build(&g, jb)) {
        for (Py_ssize_t i = 0; i < jb->n; i += BLOCK)
            invert_block(jb, &g, i, jb->n - i < BLOCK ? (int)(jb->n - i) : BLOCK);
        grid_free(&g);
        return;
    }
    for (Py_ssize_t i = 0; i < jb->n; i++) {
        double tx, ty, x, y;
        target_of(jb, i, &tx, &ty);
        int converged = invert_point(&jb->c, tx, ty, tx, ty, jb->r_max2, &x, &y);
        finish(jb, i, tx, ty, x, y, converged);
    }
}

PyDoc_STRVAR(rt_inverse_doc,
             "rt_inverse(points, coeffs, r_max, rays, ok, use_grid=True, kin=None, boundary=None)\n\n"
             "Unit rays for n points through the inverse of the radial-tangential map.\n"
             "points: n x 2 float64 (C order): distorted normalised coordinates (the tilt already\n"
             "undone) or, with kin, pixels. coeffs: 12 float64 (k1, k2, p1, p2, k3, k4, k5, k6,\n"
             "s1..s4). r_max: the largest |(x, y)| of a solution. rays: writable n x 3 float64;\n"
             "ok: writable n bytes, 1 where the point converged (and is inside the boundary);\n"
             "rays are NaN elsewhere. use_grid: start from a coarse grid's guesses (False: from\n"
             "the targets, as the numpy code). kin: 5 float64 (fx, skew, cx, fy, cy) of K.\n"
             "boundary: 2 x m float64, the valid region's azimuths (sorted, wrapped) and radii.\n"
             "Releases the GIL.");

static int optional_buffer(PyObject *obj, Py_buffer *view)
{
    if (obj == Py_None) {
        view->obj = NULL;
        view->buf = NULL;
        view->len = 0;
        return 0;
    }
    return PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS);
}

static void release(Py_buffer *view)
{
    if (view->obj)
        PyBuffer_Release(view);
}

static PyObject *rt_inverse(PyObject *self, PyObject *args)
{
    Py_buffer pts, cf, rays, ok, kin = {0}, bnd = {0};
    double r_max;
    int use_grid = 1;
    PyObject *kin_obj = Py_None, *bnd_obj = Py_None, *result = NULL;
    (void)self;
    if (!PyArg_ParseTuple(args, "y*y*dw*w*|pOO", &pts, &cf, &r_max, &rays, &ok, &use_grid, &kin_obj, &bnd_obj))
        return NULL;
    if (optional_buffer(kin_obj, &kin) < 0 || optional_buffer(bnd_obj, &bnd) < 0)
        goto done;
    Py_ssize_t n = pts.len / (Py_ssize_t)(2 * sizeof(double));
    Py_ssize_t m = bnd.len / (Py_ssize_t)(2 * sizeof(double));
    if (pts.len != n * (Py_ssize_t)(2 * sizeof(double)) || cf.len != 12 * (Py_ssize_t)sizeof(double) ||
        rays.len != n * (Py_ssize_t)(3 * sizeof(double)) || ok.len != n ||
        (kin.obj && kin.len != 5 * (Py_ssize_t)sizeof(double)) ||
        (bnd.obj && (bnd.len != m * (Py_ssize_t)(2 * sizeof(double)) || m < 2))) {
        PyErr_Format(PyExc_ValueError,
                     "expected n x 2 points, 12 coefficients, n x 3 rays, n flags, 5 K entries and 2 x m "
                     "(m >= 2) boundary values, got %zd, %zd, %zd, %zd, %zd, %zd bytes",
                     pts.len, cf.len, rays.len, ok.len, kin.len, bnd.len);
        goto done;
    }
    {
        const double *d = (const double *)cf.buf;
        job jb;
        memset(&jb, 0, sizeof jb);
        jb.c = (coeffs){d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7], d[8], d[9], d[10], d[11], 0, 0};
        jb.c.rational = jb.c.k4 != 0.0 || jb.c.k5 != 0.0 || jb.c.k6 != 0.0;
        jb.c.prism = jb.c.s1 != 0.0 || jb.c.s2 != 0.0 || jb.c.s3 != 0.0 || jb.c.s4 != 0.0;
        jb.pts = (const double *)pts.buf;
        jb.n = n;
        if (kin.obj) {
            const double *k = (const double *)kin.buf;
            jb.pixels = 1;
            jb.fx = k[0];
            jb.skew = k[1];
            jb.cx = k[2];
            jb.fy = k[3];
            jb.cy = k[4];
        }
        jb.r_max2 = r_max * r_max;
        if (bnd.obj) {
            jb.psi = (const double *)bnd.buf;
            jb.rho = jb.psi + m;
            jb.m = m;
            double r_in = INFINITY;
            for (Py_ssize_t i = 0; i < m; i++)
                r_in = jb.rho[i] < r_in ? jb.rho[i] : r_in;
            jb.r_in2 = r_in * r_in;
        }
        jb.rays = (double *)rays.buf;
        jb.ok = (uint8_t *)ok.buf;
        Py_BEGIN_ALLOW_THREADS
        invert_all(&jb, use_grid);
        Py_END_ALLOW_THREADS
    }
    Py_INCREF(Py_None);
    result = Py_None;
done:
    PyBuffer_Release(&pts);
    PyBuffer_Release(&cf);
    PyBuffer_Release(&rays);
    PyBuffer_Release(&ok);
    release(&kin);
    release(&bnd);
    return result;
}

static PyMethodDef methods[] = {
    {"rt_inverse", rt_inverse, METH_VARARGS, rt_inverse_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "camoptics.calibration._distc",
    "Exact inverse of the radial-tangential distortion (see calibration/distortion.py).", -1, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__distc(void) { return PyModule_Create(&module); }
