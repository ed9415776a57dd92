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
    double *q, *buf;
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
    scratch sc = {NULL, NULL, 0};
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
