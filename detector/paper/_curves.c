/* Section VI in C: the polynomial fits of many patches (`batch_fit._fit_many`) and the
 * decisions of many windows (`batch_decide.decide_batch`), with the same arithmetic, in the
 * same order, as the numpy code they replace, so that every value keeps its bits (the tests
 * compare them). numpy spends microseconds per call on arrays of a few dozen values; a
 * window or a patch here costs about as much as its arithmetic.
 *
 * Sums are numpy's: np.add.reduceat over a segment adds its first value to the pairwise sum
 * of the rest (`reduceat_sum`). Built with -ffp-contract=off, like _native.c. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_native.h"

/* numpy's pairwise summation of n doubles (its float64 add reduction): blocks of 128 values
 * summed in eight interleaved accumulators, longer runs split in halves of multiples of 8. */
static double pairwise_sum(const double *a, Py_ssize_t n)
{
    if (n < 8) {
        double res = 0.;
        for (Py_ssize_t i = 0; i < n; i++)
            res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        Py_ssize_t i;
        for (int k = 0; k < 8; k++)
            r[k] = a[k];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int k = 0; k < 8; k++)
                r[k] += a[i + k];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++)
            res += a[i];
        return res;
    }
    Py_ssize_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

/* np.add.reduceat's value for one segment of n >= 1 values. */
static inline double reduceat_sum(const double *a, Py_ssize_t n)
{
    return a[0] + pairwise_sum(a + 1, n - 1);
}

/* numpy.polynomial.polynomial.polyval of c[0..n-1] (lowest power first) at x, as
 * batch_fit._horner computes it: the first step is c[n-1] + x * 0. */
static inline double horner(const double *c, int n, double x)
{
    double c0 = c[n - 1] + x * 0.0;
    for (int i = 2; i <= n; i++)
        c0 = c[n - i] + c0 * x;
    return c0;
}

/* np.linspace(lo, hi, n)[i] when no row of the batch has a zero step. */
static inline double linspace_at(double lo, double hi, Py_ssize_t n, Py_ssize_t i)
{
    if (i == n - 1)
        return hi;
    double step = (hi - lo) / (double)(n - 1);
    return (double)i * step + lo;
}

/* --- fits --------------------------------------------------------------------------------------
 * fit_patches(mx, my, mid_start, count, n, origin, max_degree, tol, axis, normal, coeffs,
 * degree, scale, u_min, u_max, rms, status): `batch_fit._fit_many` for n patches, patch k's
 * mid-points being (mx, my)[mid_start[k]:][:count[k]] and origin[k] their mean. status[k]:
 * 0 fitted here, 1 lost a Cholesky pivot among the degrees tried (numpy's rank analysis
 * decides it), 2 needs the exact fit (`fit.fit_curve`). Returns False, writing nothing that
 * matters, when a patch has all its mid-points at one abscissa: np.linspace then changes
 * its formula for the whole batch, so numpy fits the batch. */
#define MAX_D 9 /* Params.max_degree's upper bound */

typedef struct {
    double *buf;
    Py_ssize_t cap;
} scratch;

static int scratch_fit(scratch *s, Py_ssize_t k)
{
    if (k <= s->cap)
        return 0;
    free(s->buf);
    s->buf = malloc(sizeof(double) * 6 * (size_t)k);
    s->cap = s->buf ? k : 0;
    if (!s->buf) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* Back substitution L[:m+1, :m+1]' c = y[:m+1] (batch_fit._solve). */
static void solve(double L[MAX_D + 1][MAX_D + 1], const double *y, int m, double *c)
{
    for (int j = m; j >= 0; j--) {
        double acc = y[j];
        for (int k = j + 1; k <= m; k++)
            acc -= L[k][j] * c[k];
        c[j] = acc / L[j][j];
    }
}

/* 0, 1 or 2 as `status` above; -1 on a zero step (see fit_patches). */
static int fit_one(const double *mx, const double *my, Py_ssize_t K, const double *origin, int D, double tol,
                   double *axis, double *normal, double *coeffs, int64_t *degree, double *scale_out,
                   double *umin_out, double *umax_out, double *rms_out, scratch *sc)
{
    double *qx = sc->buf, *qy = qx + K, *u = qy + K, *v = u + K, *s = v + K, *tmp = s + K;
    for (Py_ssize_t i = 0; i < K; i++) {
        qx[i] = mx[i] - origin[0];
        qy[i] = my[i] - origin[1];
    }
    for (Py_ssize_t i = 0; i < K; i++)
        tmp[i] = qx[i] * qx[i];
    double sxx = reduceat_sum(tmp, K);
    for (Py_ssize_t i = 0; i < K; i++)
        tmp[i] = qx[i] * qy[i];
    double sxy = reduceat_sum(tmp, K);
    for (Py_ssize_t i = 0; i < K; i++)
        tmp[i] = qy[i] * qy[i];
    double syy = reduceat_sum(tmp, K);
    /* the principal axis, in _fit_many's stable form */
    double half = (sxx - syy) / 2, r = hypot(half, sxy);
    double ax = sxx >= syy ? half + r : sxy, ay = sxx >= syy ? sxy : -half + r;
    double norm = hypot(ax, ay), trace = sxx + syy;
    int bad = !(2 * r > 1e-6 * trace) || !(norm > 0); /* _MIN_AXIS_GAP */
    if (!(norm > 0))
        norm = 1.0;
    ax = ax / norm;
    ay = ay / norm;
    if ((ax < 0) || ((ax == 0) && (ay < 0))) {
        ax = -ax;
        ay = -ay;
    }
    double nx = -ay, ny = ax;
    for (Py_ssize_t i = 0; i < K; i++) {
        u[i] = qx[i] * ax + qy[i] * ay;
        v[i] = qx[i] * nx + qy[i] * ny;
    }
    /* the inputs are whole pixel coordinates and their mean: no nan to propagate */
    double u_min = u[0], u_max = u[0];
    for (Py_ssize_t i = 1; i < K; i++) {
        u_min = u[i] < u_min ? u[i] : u_min;
        u_max = u[i] > u_max ? u[i] : u_max;
    }
    double scale = fmax(fmax(-u_min, u_max), 1e-6);
    double s_lo = u_min / scale, s_hi = u_max / scale;
    if (s_hi - s_lo == 0)
        return -1;
    if (bad)
        return 2; /* fit.fit_curve redoes all of it */
    for (Py_ssize_t i = 0; i < K; i++)
        s[i] = u[i] / scale;
    /* power sums S[k] = sum s^k, T[k] = sum s^k v, the powers made one after the other */
    double S[2 * MAX_D + 1], T[MAX_D + 1];
    S[0] = (double)K;
    T[0] = reduceat_sum(v, K);
    double *power = u; /* u is no longer needed */
    memcpy(power, s, sizeof(double) * (size_t)K);
    for (int k = 1; k <= 2 * D; k++) {
        if (k > 1)
            for (Py_ssize_t i = 0; i < K; i++)
                power[i] = power[i] * s[i];
        S[k] = reduceat_sum(power, K);
        if (k <= D) {
            for (Py_ssize_t i = 0; i < K; i++)
                tmp[i] = power[i] * v[i];
            T[k] = reduceat_sum(tmp, K);
        }
    }
    for (Py_ssize_t i = 0; i < K; i++)
        tmp[i] = v[i] * v[i];
    double V2 = reduceat_sum(tmp, K);
    /* Cholesky factor of the Gram matrix, term by term as _fit_many writes it */
    double L[MAX_D + 1][MAX_D + 1], y[MAX_D + 1];
    int pivot_ok[MAX_D + 1];
    memset(L, 0, sizeof(L));
    for (int j = 0; j <= D; j++) {
        double dj = S[2 * j];
        for (int k = 0; k < j; k++)
            dj -= L[j][k] * L[j][k];
        pivot_ok[j] = dj > 1e-10 * S[2 * j]; /* _MIN_PIVOT */
        L[j][j] = sqrt(pivot_ok[j] ? dj : 1.0);
        for (int i = j + 1; i <= D; i++) {
            double acc = S[i + j];
            for (int k = 0; k < j; k++)
                acc -= L[i][k] * L[j][k];
            L[i][j] = acc / L[j][j];
        }
    }
    for (int j = 0; j <= D; j++) {
        double acc = T[j];
        for (int k = 0; k < j; k++)
            acc -= L[j][k] * y[k];
        y[j] = acc / L[j][j];
    }
    Py_ssize_t top = K - 2 < 1 ? 1 : (K - 2 > D ? D : K - 2);
    for (int j = 0; j <= top; j++)
        if (!pivot_ok[j])
            return 1; /* a lost pivot among the degrees tried: numpy's _ranks */
    /* residuals of every degree from the factor; near the tolerance, the exact fit decides */
    double rms[MAX_D + 1], y2 = 0.0;
    int exact = 0, candidate[MAX_D + 1], rms_ok[MAX_D + 1];
    double tol_margin = 1e-9 * fmax(1.0, tol); /* _RMS_MARGIN */
    for (int m = 0; m <= D; m++) {
        y2 = m ? y2 + y[m] * y[m] : y[0] * y[0];
        rms[m] = sqrt(fmax(V2 - y2, 0.0) / (double)K);
        double slack = 1e-12 * (V2 + y2) / (double)K + tol_margin;
        if (m >= 1 && m <= top && fabs(rms[m] * rms[m] - tol * tol) <= slack)
            exact = 1;
        rms_ok[m] = rms[m] <= tol;
        candidate[m] = m <= top && rms_ok[m] && (m == 0 || !rms_ok[m - 1]);
    }
    candidate[0] = candidate[1] = 0;
    double c[MAX_D + 1], d2c[MAX_D + 1];
    for (int m = 3; m <= D; m++) { /* the wiggle test of the second derivative at 33 points */
        if (!candidate[m])
            continue;
        solve(L, y, m, c);
        /* polyder twice, zero-padded to m + 1 terms */
        double d1[MAX_D + 1];
        for (int j = 0; j <= m; j++)
            d1[j] = d2c[j] = 0.0;
        for (int j = m; j >= 1; j--)
            d1[j - 1] = (double)j * c[j];
        for (int j = m; j >= 1; j--)
            d2c[j - 1] = (double)j * d1[j];
        double vals[33], big = 0.0;
        for (int i = 0; i < 33; i++) {
            vals[i] = horner(d2c, m + 1, linspace_at(s_lo, s_hi, 33, i));
            big = fabs(vals[i]) > big ? fabs(vals[i]) : big;
        }
        double tiny = 1e-9 * fmax(1.0, big);
        int pos = 0, neg = 0;
        for (int i = 0; i < 33; i++) {
            pos |= vals[i] > tiny;
            neg |= vals[i] < -tiny;
        }
        if (pos && neg)
            candidate[m] = 0;
    }
    int deg = 1;
    for (int m = 2; m <= D; m++)
        if (candidate[m])
            deg = m;
    solve(L, y, deg, c);
    axis[0] = ax;
    axis[1] = ay;
    normal[0] = nx;
    normal[1] = ny;
    for (int j = 0; j <= D; j++)
        coeffs[j] = j <= deg ? c[j] : 0.0;
    *degree = deg;
    *scale_out = scale;
    *umin_out = u_min;
    *umax_out = u_max;
    *rms_out = rms[deg];
    return exact ? 2 : 0;
}

PyObject *fit_patches(PyObject *self, PyObject *args)
{
    Py_buffer xb, yb, sb, kb, ob, ab, nb, cb, db, scb, lob, hib, rb, stb;
    Py_ssize_t n, D;
    double tol;
    if (!PyArg_ParseTuple(args, "y*y*y*y*ny*ndw*w*w*w*w*w*w*w*w*", &xb, &yb, &sb, &kb, &n, &ob, &D, &tol, &ab, &nb,
                          &cb, &db, &scb, &lob, &hib, &rb, &stb))
        return NULL;
    PyObject *ret = NULL;
    scratch sc = {NULL, 0};
    Py_ssize_t f8 = (Py_ssize_t)sizeof(double), M = xb.len / f8;
    if (D < 1 || D > MAX_D) {
        PyErr_SetString(PyExc_ValueError, "max_degree: must be 1 to 9");
        goto done;
    }
    if (check_size(&yb, M * f8, "my") || check_size(&sb, n * 8, "mid_start") || check_size(&kb, n * 8, "count") ||
        check_size(&ob, 2 * n * f8, "origin") || check_size(&ab, 2 * n * f8, "axis") ||
        check_size(&nb, 2 * n * f8, "normal") || check_size(&cb, (D + 1) * n * f8, "coeffs") ||
        check_size(&db, n * 8, "degree") || check_size(&scb, n * f8, "scale") || check_size(&lob, n * f8, "u_min") ||
        check_size(&hib, n * f8, "u_max") || check_size(&rb, n * f8, "rms") || check_size(&stb, n, "status"))
        goto done;
    const int64_t *start = sb.buf, *count = kb.buf;
    for (Py_ssize_t k = 0; k < n; k++) {
        if (count[k] < 2 || start[k] < 0 || start[k] > M - count[k]) {
            PyErr_SetString(PyExc_ValueError, "mid_start, count: a patch outside the mid-points, or below 2");
            goto done;
        }
        if (scratch_fit(&sc, count[k]))
            goto done;
    }
    const double *mx = xb.buf, *my = yb.buf, *origin = ob.buf;
    uint8_t *status = stb.buf;
    int ok = 1;
    for (Py_ssize_t k = 0; k < n && ok; k++) {
        int st = fit_one(mx + start[k], my + start[k], count[k], origin + 2 * k, (int)D, tol, (double *)ab.buf + 2 * k,
                         (double *)nb.buf + 2 * k, (double *)cb.buf + (D + 1) * k, (int64_t *)db.buf + k,
                         (double *)scb.buf + k, (double *)lob.buf + k, (double *)hib.buf + k, (double *)rb.buf + k, &sc);
        if (st < 0)
            ok = 0;
        else
            status[k] = (uint8_t)st;
    }
    ret = PyBool_FromLong(ok);
done:
    free(sc.buf);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&yb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&kb);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&ab);
    PyBuffer_Release(&nb);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&db);
    PyBuffer_Release(&scb);
    PyBuffer_Release(&lob);
    PyBuffer_Release(&hib);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&stb);
    return ret;
}

/* --- decisions -----------------------------------------------------------------------------------
 * decide_windows(origin, axis, normal, coeffs, n_coef, degree, scale, mean, fitted, n_patch,
 * boxes, d_w, n_win, ent_window, ent_patch, n_ent, margin, min_angle, on_curve_tol, W, H,
 * valid, x, y, over, under, confidence, over_angle, under_angle, distances):
 * `batch_decide.decide_batch` (so `decide.decide`, window by window). The outputs come in
 * zeroed (distances inf) and only decided windows are written. Returns False, having written
 * nothing, when a window's region gives a curve a zero-length stretch (np.linspace would
 * change its formula for the whole batch). */

typedef struct {
    const double *o, *a, *nrm, *c, *scale, *mean;
    const int64_t *degree;
    const uint8_t *fitted;
    int n_coef; /* max_degree + 1: coeffs rows are zero-padded */
} curves;

#define N_SAMPLES 96      /* intersect.sample's default */
#define N_ON_CURVE 192    /* intersect.distance_to_curve's */
#define BLOCK 8           /* segments whose bounding box is tested at once */
#define N_BLOCKS ((N_SAMPLES - 1 + BLOCK - 1) / BLOCK)

/* np.remainder(a, b) (numpy's divmod rule: the result takes the divisor's sign) */
static inline double py_mod(double a, double b)
{
    double mod = fmod(a, b);
    if (!b)
        return mod;
    if (mod) {
        if ((b < 0) != (mod < 0))
            mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

static inline double crossing(double a, double b)
{
    double d = py_mod(fabs(a - b), 180.0), e = 180.0 - d;
    return e < d ? e : d;
}

/* batch_decide._angles: the curve's direction where (x, y) projects onto it, [0, 180) deg */
static double angle_at(const curves *cv, Py_ssize_t p, double x, double y)
{
    const double *o = cv->o + 2 * p, *a = cv->a + 2 * p, *nrm = cv->nrm + 2 * p, *c = cv->c + cv->n_coef * p;
    double der[MAX_D + 1];
    int n = cv->n_coef;
    for (int j = 0; j < n; j++)
        der[j] = 0.0;
    for (int j = n - 1; j >= 1; j--)
        der[j - 1] = (double)j * c[j];
    double u = (x - o[0]) * a[0] + (y - o[1]) * a[1];
    double slope = horner(der, n, u / cv->scale[p]) / cv->scale[p];
    double dx = a[0] + slope * nrm[0], dy = a[1] + slope * nrm[1];
    double ang = py_mod(atan2(dy, dx) * (180.0 / 3.14159265358979323846), 180.0);
    return ang < 180.0 ? ang : 0.0;
}

/* the stretch of curve p's axis that covers `region` (intersect.sample's us.min(), us.max()) */
static void axis_stretch(const curves *cv, Py_ssize_t p, const double *rg, double *lo, double *hi)
{
    const double *o = cv->o + 2 * p, *a = cv->a + 2 * p;
    double cx[4] = {rg[0], rg[2], rg[0], rg[2]}, cy[4] = {rg[1], rg[1], rg[3], rg[3]};
    for (int k = 0; k < 4; k++) {
        double us = (cx[k] - o[0]) * a[0] + (cy[k] - o[1]) * a[1];
        *lo = !k || us < *lo ? us : *lo;
        *hi = !k || us > *hi ? us : *hi;
    }
}

/* the curve's point at abscissa u, with the first `n` coefficients (x, y as _sample adds them) */
static inline void point_at(const curves *cv, Py_ssize_t p, int n, double u, double *x, double *y)
{
    const double *o = cv->o + 2 * p, *a = cv->a + 2 * p, *nrm = cv->nrm + 2 * p;
    double v = horner(cv->c + cv->n_coef * p, n, u / cv->scale[p]);
    *x = o[0] + u * a[0] + v * nrm[0];
    *y = o[1] + u * a[1] + v * nrm[1];
}

typedef struct {
    double x[N_SAMPLES], y[N_SAMPLES];
    double lo_x[N_BLOCKS], hi_x[N_BLOCKS], lo_y[N_BLOCKS], hi_y[N_BLOCKS];
    double all_lo_x, all_hi_x, all_lo_y, all_hi_y, size;
    Py_ssize_t patch;
    int straight;
    double direction;
} polyline;

static void make_polyline(const curves *cv, Py_ssize_t p, const double *rg, polyline *pl)
{
    double lo, hi;
    axis_stretch(cv, p, rg, &lo, &hi);
    int n = (int)cv->degree[p] + 1; /* _horner_by_degree: the padding skipped */
    for (int i = 0; i < N_SAMPLES; i++)
        point_at(cv, p, n, linspace_at(lo, hi, N_SAMPLES, i), &pl->x[i], &pl->y[i]);
    double size = 0.0;
    for (int b = 0; b < N_BLOCKS; b++) {
        int i0 = b * BLOCK, i1 = i0 + BLOCK < N_SAMPLES - 1 ? i0 + BLOCK : N_SAMPLES - 1;
        double lx = pl->x[i0], hx = lx, ly = pl->y[i0], hy = ly;
        for (int i = i0 + 1; i <= i1; i++) {
            lx = fmin(lx, pl->x[i]);
            hx = fmax(hx, pl->x[i]);
            ly = fmin(ly, pl->y[i]);
            hy = fmax(hy, pl->y[i]);
        }
        pl->lo_x[b] = lx;
        pl->hi_x[b] = hx;
        pl->lo_y[b] = ly;
        pl->hi_y[b] = hy;
        pl->all_lo_x = b ? fmin(pl->all_lo_x, lx) : lx;
        pl->all_hi_x = b ? fmax(pl->all_hi_x, hx) : hx;
        pl->all_lo_y = b ? fmin(pl->all_lo_y, ly) : ly;
        pl->all_hi_y = b ? fmax(pl->all_hi_y, hy) : hy;
        size = fmax(size, fmax(fmax(fabs(lx), fabs(hx)), fmax(fabs(ly), fabs(hy))));
    }
    pl->size = size;
    pl->patch = p;
    pl->straight = cv->degree[p] == 1;
    /* a straight fit has one direction everywhere: decide's angle test at a hit is this one */
    if (pl->straight)
        pl->direction = angle_at(cv, p, cv->o[2 * p], cv->o[2 * p + 1]);
}

typedef struct {
    int found;
    double key, x, y;
    Py_ssize_t pair;
    int i, j;
} best_hit;

static inline int before(const best_hit *b, double key, Py_ssize_t pair, int i, int j)
{
    if (!b->found || key < b->key)
        return 1;
    if (key > b->key)
        return 0;
    return pair < b->pair || (pair == b->pair && (i < b->i || (i == b->i && j < b->j)));
}

/* intersect.intersect of two polylines in `rg`, each hit put through decide's tests; boxes
 * of BLOCK segments apart by more than `eps` (far above the rounding of the coordinates)
 * cannot hold a hit, and are skipped. */
static void pair_hits(const curves *cv, const polyline *A, const polyline *B, const double *rg, double W, double H,
                      double min_angle, double cx, double cy, Py_ssize_t pair, best_hit *best)
{
    double eps = 1e-6 * (1.0 + fmax(A->size, B->size));
    if (A->all_lo_x > B->all_hi_x + eps || B->all_lo_x > A->all_hi_x + eps || A->all_lo_y > B->all_hi_y + eps ||
        B->all_lo_y > A->all_hi_y + eps)
        return;
    for (int ba = 0; ba < N_BLOCKS; ba++) {
        if (A->lo_x[ba] > B->all_hi_x + eps || B->all_lo_x > A->hi_x[ba] + eps || A->lo_y[ba] > B->all_hi_y + eps ||
            B->all_lo_y > A->hi_y[ba] + eps)
            continue;
        for (int bb = 0; bb < N_BLOCKS; bb++) {
            if (A->lo_x[ba] > B->hi_x[bb] + eps || B->lo_x[bb] > A->hi_x[ba] + eps ||
                A->lo_y[ba] > B->hi_y[bb] + eps || B->lo_y[bb] > A->hi_y[ba] + eps)
                continue;
            int i1 = ba * BLOCK + BLOCK < N_SAMPLES - 1 ? ba * BLOCK + BLOCK : N_SAMPLES - 1;
            int j1 = bb * BLOCK + BLOCK < N_SAMPLES - 1 ? bb * BLOCK + BLOCK : N_SAMPLES - 1;
            for (int i = ba * BLOCK; i < i1; i++) {
                double px = A->x[i], py = A->y[i], rx = A->x[i + 1] - px, ry = A->y[i + 1] - py;
                for (int j = bb * BLOCK; j < j1; j++) {
                    double qx = B->x[j], qy = B->y[j], sx = B->x[j + 1] - qx, sy = B->y[j + 1] - qy;
                    double denom = rx * sy - ry * sx;
                    if (denom == 0)
                        continue;
                    double qpx = qx - px, qpy = qy - py;
                    double t = (qpx * sy - qpy * sx) / denom, w = (qpx * ry - qpy * rx) / denom;
                    if (!(t >= 0 && t < 1 && w >= 0 && w < 1))
                        continue;
                    double hx = px + t * rx, hy = py + t * ry;
                    if (!(rg[0] <= hx && hx <= rg[2] && rg[1] <= hy && hy <= rg[3]))
                        continue;
                    if (!(hx >= 0 && hx < W && hy >= 0 && hy < H))
                        continue;
                    double key = hypot(hx - cx, hy - cy);
                    if (!before(best, key, pair, i, j))
                        continue;
                    if (crossing(angle_at(cv, A->patch, hx, hy), angle_at(cv, B->patch, hx, hy)) < min_angle)
                        continue;
                    *best = (best_hit){1, key, hx, hy, pair, i, j};
                }
            }
        }
    }
}

/* intersect.distance_to_curve(curve p, (x, y), region) <= tol */
static int on_curve(const curves *cv, Py_ssize_t p, const double *rg, double x, double y, double tol)
{
    double lo, hi;
    axis_stretch(cv, p, rg, &lo, &hi);
    /* batch_decide._on_curve's cut: a sample is at least as far from the point as along the
     * curve's axis, so only the samples whose u lies within tol (plus a margin far above the
     * rounding) of the point's, and two more on either side, can be within tol */
    const double *o = cv->o + 2 * p, *a = cv->a + 2 * p, *c = cv->c + cv->n_coef * p;
    double up = (x - o[0]) * a[0] + (y - o[1]) * a[1];
    double u_abs = fmax(fabs(lo), fabs(hi)), s_abs = 2 * u_abs / cv->scale[p] + 1;
    double v_abs = fabs(c[cv->n_coef - 1]);
    for (int j = cv->n_coef - 2; j >= 0; j--)
        v_abs = v_abs * s_abs + fabs(c[j]);
    double reach = tol + 1e-6 * (1 + fabs(o[0]) + fabs(o[1]) + fabs(x) + fabs(y) + u_abs + 2 * v_abs);
    double step = (hi - lo) / (N_ON_CURVE - 1);
    int k0 = 0, k1 = N_ON_CURVE - 1;
    if (isfinite(reach) && step > 1e-9 * (1 + u_abs)) {
        double f0 = floor((up - reach - lo) / step) - 2, f1 = floor((up + reach - lo) / step) + 2;
        if (isfinite(f0) && isfinite(f1)) {
            k0 = f0 < 0 ? 0 : (f0 > N_ON_CURVE ? N_ON_CURVE : (int)f0);
            k1 = f1 < -1 ? -1 : (f1 > N_ON_CURVE - 1 ? N_ON_CURVE - 1 : (int)f1);
        }
    }
    for (int k = k0; k <= k1; k++) {
        double qx, qy;
        point_at(cv, p, cv->n_coef, linspace_at(lo, hi, N_ON_CURVE, k), &qx, &qy);
        if (hypot(qx - x, qy - y) <= tol)
            return 1;
    }
    return 0;
}

static void region_of(const int64_t *box, double margin, double *rg)
{
    double b0 = (double)box[0], b1 = (double)box[1], b2 = (double)box[2], b3 = (double)box[3];
    double mx = margin * (b2 - b0), my = margin * (b3 - b1);
    rg[0] = b0 - mx;
    rg[1] = b1 - my;
    rg[2] = b2 + mx;
    rg[3] = b3 + my;
}

/* one window: its entries e0 .. e1-1 (patches in the window's order) */
static void decide_one(const curves *cv, const int64_t *box, double d_w, const int64_t *ent_patch, Py_ssize_t e0,
                       Py_ssize_t e1, Py_ssize_t w, double margin, double min_angle, double tol, double W, double H,
                       polyline *pl, double *dist, uint8_t *valid, double *ox, double *oy, int64_t *over,
                       int64_t *under, double *conf, double *a_over_out, double *a_under_out)
{
    double rg[4];
    region_of(box, margin, rg);
    double cx = ((double)box[0] + (double)box[2]) / 2, cy = ((double)box[1] + (double)box[3]) / 2;
    int ns = 0;
    for (Py_ssize_t e = e0; e < e1; e++)
        if (cv->fitted[ent_patch[e]])
            make_polyline(cv, ent_patch[e], rg, &pl[ns++]);
    best_hit best = {0, 0.0, 0.0, 0.0, 0, 0, 0};
    Py_ssize_t pair = 0;
    for (int a = 0; a < ns; a++)
        for (int b = a + 1; b < ns; b++, pair++) {
            if (pl[a].straight && pl[b].straight && crossing(pl[a].direction, pl[b].direction) < min_angle)
                continue; /* every hit of theirs fails the angle test */
            pair_hits(cv, &pl[a], &pl[b], rg, W, H, min_angle, cx, cy, pair, &best);
        }
    if (!best.found)
        return;
    double px = best.x, py = best.y;
    Py_ssize_t over_e = -1, n_through = 0;
    for (Py_ssize_t e = e0; e < e1; e++) {
        Py_ssize_t p = ent_patch[e];
        if (!cv->fitted[p])
            continue;
        dist[e] = hypot(cv->mean[2 * p] - px, cv->mean[2 * p + 1] - py);
    }
    /* through the tangle: the on-curve test; on top, the least d_j (then the lowest index) */
    uint8_t through[e1 - e0];
    for (Py_ssize_t e = e0; e < e1; e++) {
        Py_ssize_t p = ent_patch[e];
        through[e - e0] = cv->fitted[p] && on_curve(cv, p, rg, px, py, tol);
        if (through[e - e0]) {
            n_through++;
            if (over_e < 0 || dist[e] < dist[over_e])
                over_e = e;
        }
    }
    if (n_through < 2)
        return;
    double a_over = angle_at(cv, ent_patch[over_e], px, py), a_under = 0.0, best_cross = 0.0;
    Py_ssize_t under_e = -1;
    for (Py_ssize_t e = e0; e < e1; e++) { /* below: the widest crossing angle, then the lowest index */
        if (!through[e - e0] || e == over_e)
            continue;
        double ang = angle_at(cv, ent_patch[e], px, py), cr = crossing(a_over, ang);
        if (under_e < 0 || cr > best_cross) {
            under_e = e;
            best_cross = cr;
            a_under = ang;
        }
    }
    if (crossing(a_over, a_under) < min_angle)
        return;
    valid[w] = 1;
    ox[w] = px;
    oy[w] = py;
    over[w] = over_e - e0;
    under[w] = under_e - e0;
    a_over_out[w] = a_over;
    a_under_out[w] = a_under;
    double c = (d_w - dist[over_e]) / d_w;
    conf[w] = c < 0.0 ? 0.0 : (c > 1.0 ? 1.0 : c);
}

PyObject *decide_windows(PyObject *self, PyObject *args)
{
    enum { N_IN = 12, N_OUT = 9 };
    Py_buffer b[N_IN + N_OUT];
    Py_ssize_t n_coef, n_patch, n_win, n_ent;
    double margin, min_angle, tol, W, H;
    if (!PyArg_ParseTuple(args, "y*y*y*y*ny*y*y*y*ny*y*ny*y*ndddddw*w*w*w*w*w*w*w*w*", &b[0], &b[1], &b[2], &b[3],
                          &n_coef, &b[4], &b[5], &b[6], &b[7], &n_patch, &b[8], &b[9], &n_win, &b[10], &b[11], &n_ent,
                          &margin, &min_angle, &tol, &W, &H, &b[12], &b[13], &b[14], &b[15], &b[16], &b[17], &b[18],
                          &b[19], &b[20]))
        return NULL;
    PyObject *ret = NULL;
    polyline *pl = NULL;
    const Py_ssize_t f8 = 8, np_ = n_patch, nw = n_win, ne = n_ent;
    const Py_ssize_t sizes[N_IN + N_OUT] = {2 * np_ * f8, 2 * np_ * f8, 2 * np_ * f8, n_coef * np_ * f8, np_ * 8,
                                            np_ * f8, 2 * np_ * f8, np_, 4 * nw * 8, nw * f8, ne * 8, ne * 8,
                                            nw, nw * f8, nw * f8, nw * 8, nw * 8, nw * f8, nw * f8, nw * f8, ne * f8};
    static const char *names[N_IN + N_OUT] = {"origin", "axis", "normal", "coeffs", "degree", "scale", "mean",
                                               "fitted", "boxes", "d_w", "ent_window", "ent_patch", "valid", "x", "y",
                                               "over", "under", "confidence", "over_angle", "under_angle",
                                               "distances"};
    if (n_coef < 1 || n_coef > MAX_D + 1) {
        PyErr_SetString(PyExc_ValueError, "n_coef: must be 1 to 10");
        goto done;
    }
    for (int k = 0; k < N_IN + N_OUT; k++)
        if (check_size(&b[k], sizes[k], names[k]))
            goto done;
    curves cv = {b[0].buf, b[1].buf, b[2].buf, b[3].buf, b[5].buf, b[6].buf, b[4].buf, b[7].buf, (int)n_coef};
    const int64_t *boxes = b[8].buf, *ent_window = b[10].buf, *ent_patch = b[11].buf;
    Py_ssize_t widest = 0, run = 0;
    for (Py_ssize_t e = 0; e < ne; e++) {
        if (ent_window[e] < 0 || ent_window[e] >= nw || (e && ent_window[e] < ent_window[e - 1]) ||
            ent_patch[e] < 0 || ent_patch[e] >= np_) {
            PyErr_SetString(PyExc_ValueError, "ent_window, ent_patch: windows must not decrease, each index in range");
            goto done;
        }
        run = e && ent_window[e] == ent_window[e - 1] ? run + 1 : 1;
        widest = run > widest ? run : widest;
        if (cv.degree[ent_patch[e]] < 0 || cv.degree[ent_patch[e]] >= n_coef) {
            PyErr_SetString(PyExc_ValueError, "degree: must be below n_coef");
            goto done;
        }
    }
    /* a zero-length stretch changes np.linspace's formula for every curve sampled with it */
    for (Py_ssize_t e = 0; e < ne; e++) {
        if (!cv.fitted[ent_patch[e]])
            continue;
        double rg[4], lo, hi;
        region_of(boxes + 4 * ent_window[e], margin, rg);
        axis_stretch(&cv, ent_patch[e], rg, &lo, &hi);
        if ((hi - lo) / (N_SAMPLES - 1) == 0 || (hi - lo) / (N_ON_CURVE - 1) == 0) {
            ret = Py_False;
            Py_INCREF(ret);
            goto done;
        }
    }
    pl = malloc(sizeof(polyline) * (size_t)(widest ? widest : 1));
    if (!pl) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t e0 = 0, e1; e0 < ne; e0 = e1) {
        for (e1 = e0 + 1; e1 < ne && ent_window[e1] == ent_window[e0]; e1++)
            ;
        Py_ssize_t w = ent_window[e0];
        decide_one(&cv, boxes + 4 * w, ((double *)b[9].buf)[w], ent_patch, e0, e1, w, margin, min_angle, tol, W, H,
                   pl, b[20].buf, b[12].buf, b[13].buf, b[14].buf, b[15].buf, b[16].buf, b[17].buf, b[18].buf,
                   b[19].buf);
    }
    ret = Py_True;
    Py_INCREF(ret);
done:
    free(pl);
    for (int k = 0; k < N_IN + N_OUT; k++)
        PyBuffer_Release(&b[k]);
    return ret;
}
