/* The wire mask's foreground score in C (`detector/strands/mask.py`: foreground_score): the same values as the numpy/OpenCV code beside them.
 * Built with -ffp-contract=off: the score must round as numpy's float32 does. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_native.h"

/* --- foreground score ---------------------------------------------------------------------------
 * foreground_distance_indexed(index_a, lab_a, na, index_b, lab_b, nb, n, out):
 * out[i] = 2 sqrt((0.7 dL)^2 + da^2 + db^2) in float32, d the difference of pixel i's uint8 Lab
 * colours lab_a[index_a[i]] and lab_b[index_b[i]] (uint16 indices into tables of na and nb
 * triples), rounded step
 * by step as strands_mask._distance_numpy rounds it. An empty index stands for 0, 1, ... n-1
 * (a table of every pixel). The squares are looked up (each the
 * float the inline arithmetic gives), the square roots taken in a loop of their own, where
 * they vectorise (sqrtps rounds as sqrtss). */
static inline float weighted_square(const uint8_t *p, const uint8_t *q, const float *sq_l, const float *sq_ab)
{
    float s = sq_l[p[0] - q[0] + 255];
    s += sq_ab[p[1] - q[1] + 255];
    s += sq_ab[p[2] - q[2] + 255];
    return s;
}

static void indexed_loop(const uint16_t *restrict ia, const uint8_t *restrict la, const uint16_t *restrict ib,
                         const uint8_t *restrict lb, Py_ssize_t n, float *restrict out)
{
    float sq_l[511], sq_ab[511];
    for (int d = -255; d <= 255; d++) {
        float dl = (float)d * 0.7f, dab = (float)d;
        sq_l[d + 255] = dl * dl;
        sq_ab[d + 255] = dab * dab;
    }
    /* one loop per kind of index, so that the common one (both tables) has no test inside */
    if (ia && ib)
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = weighted_square(la + 3 * (Py_ssize_t)ia[i], lb + 3 * (Py_ssize_t)ib[i], sq_l, sq_ab);
    else if (ib)
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = weighted_square(la + 3 * i, lb + 3 * (Py_ssize_t)ib[i], sq_l, sq_ab);
    else if (ia)
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = weighted_square(la + 3 * (Py_ssize_t)ia[i], lb + 3 * i, sq_l, sq_ab);
    else
        for (Py_ssize_t i = 0; i < n; i++)
            out[i] = weighted_square(la + 3 * i, lb + 3 * i, sq_l, sq_ab);
    for (Py_ssize_t i = 0; i < n; i++)
        out[i] = sqrtf(out[i]) * 2.0f;
}

static int check_indices(const uint16_t *idx, Py_ssize_t n, Py_ssize_t limit)
{
    uint16_t worst = 0;
    for (Py_ssize_t i = 0; i < n; i++)
        worst = idx[i] > worst ? idx[i] : worst;
    if (n && (Py_ssize_t)worst >= limit) {
        PyErr_SetString(PyExc_ValueError, "colour index out of range");
        return -1;
    }
    return 0;
}

PyObject *foreground_distance_indexed(PyObject *self, PyObject *args)
{
    Py_buffer xa, la, xb, lb, o;
    Py_ssize_t na, nb, n;
    if (!PyArg_ParseTuple(args, "y*y*ny*y*nnw*", &xa, &la, &na, &xb, &lb, &nb, &n, &o))
        return NULL;
    PyObject *ret = NULL;
    const uint16_t *ia = xa.len ? xa.buf : NULL, *ib = xb.len ? xb.buf : NULL;
    if ((ia && check_size(&xa, n * (Py_ssize_t)sizeof(uint16_t), "index_a")) || check_size(&la, 3 * na, "lab_a") ||
        (ib && check_size(&xb, n * (Py_ssize_t)sizeof(uint16_t), "index_b")) || check_size(&lb, 3 * nb, "lab_b") ||
        check_size(&o, n * (Py_ssize_t)sizeof(float), "out") || (ia ? check_indices(ia, n, na) : na != n) ||
        (ib ? check_indices(ib, n, nb) : nb != n)) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "without an index, a table needs a row per pixel");
        goto done;
    }
    indexed_loop(ia, la.buf, ib, lb.buf, n, o.buf);
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&xa);
    PyBuffer_Release(&la);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&lb);
    PyBuffer_Release(&o);
    return ret;
}
