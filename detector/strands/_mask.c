/* The wire mask's foreground score and quarter-size background in C (`detector/strands/mask.py`:
 * foreground_score, quarter): the same values as the numpy/OpenCV code beside them.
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

/* area_quarter(src, h, w, channels, out, dh, dw): cv2.resize(src, None, fx=0.25, fy=0.25,
 * interpolation=cv2.INTER_AREA) of a uint8 image, bit for bit (dh, dw = round(h / 4), round(w / 4),
 * halves to even): each output pixel the mean of its 4x4 block, rounded half to even; a block
 * cut by the image's edge the mean of the pixels it has, (float)sum / count rounded so, as
 * OpenCV's integer-scale area path computes them. OpenCV's own takes about 0.8 ms on a 640x480
 * colour image on one core, through a table of offsets per pixel; this about a tenth. */
PyObject *area_quarter(PyObject *self, PyObject *args)
{
    Py_buffer sb, ob;
    Py_ssize_t h, w, cn, dh, dw;
    if (!PyArg_ParseTuple(args, "y*nnnw*nn", &sb, &h, &w, &cn, &ob, &dh, &dw))
        return NULL;
    PyObject *ret = NULL;
    if (check_size(&sb, h * w * cn, "src") || check_size(&ob, dh * dw * cn, "out"))
        goto done;
    if (h < 1 || w < 1 || cn < 1 || cn > 4 || dh < 1 || dw < 1 || 4 * (dh - 1) >= h || 4 * (dw - 1) >= w) {
        PyErr_SetString(PyExc_ValueError, "sizes: every output pixel needs a pixel of its block");
        goto done;
    }
    const uint8_t *src = sb.buf;
    uint8_t *out = ob.buf;
    Py_ssize_t row = w * cn;
    uint16_t *restrict acc = malloc((size_t)row * sizeof(uint16_t)); /* a block row's column sums */
    if (!acc) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t dy = 0; dy < dh; dy++) {
        Py_ssize_t rows = h - 4 * dy < 4 ? h - 4 * dy : 4;
        const uint8_t *restrict r = src + 4 * dy * row;
        if (rows == 4) {
            for (Py_ssize_t i = 0; i < row; i++)
                acc[i] = (uint16_t)(r[i] + r[row + i] + r[2 * row + i] + r[3 * row + i]);
        } else {
            for (Py_ssize_t i = 0; i < row; i++)
                acc[i] = r[i];
            for (Py_ssize_t y = 1; y < rows; y++)
                for (Py_ssize_t i = 0; i < row; i++)
                    acc[i] += r[y * row + i];
        }
        uint8_t *o = out + dy * dw * cn;
        Py_ssize_t dx = 0;
        if (rows == 4 && cn == 3) /* the common case, unrolled: whole blocks of a colour image */
            for (; dx < dw && 4 * dx + 4 <= w; dx++) {
                const uint16_t *a = acc + 12 * dx;
                for (int c = 0; c < 3; c++) {
                    unsigned sum = (unsigned)a[c] + a[3 + c] + a[6 + c] + a[9 + c];
                    o[3 * dx + c] = (uint8_t)((sum + 7 + ((sum >> 4) & 1)) >> 4);
                }
            }
        for (; dx < dw; dx++) {
            Py_ssize_t cols = w - 4 * dx < 4 ? w - 4 * dx : 4;
            const uint16_t *a = acc + 4 * dx * cn;
            for (Py_ssize_t c = 0; c < cn; c++) {
                unsigned sum = 0, v;
                for (Py_ssize_t x = 0; x < cols; x++)
                    sum += a[x * cn + c];
                if (rows == 4 && cols == 4)
                    v = (sum + 7 + ((sum >> 4) & 1)) >> 4; /* sum / 16, half to even */
                else
                    v = (unsigned)lrintf((float)sum / (float)(rows * cols));
                o[dx * cn + c] = (uint8_t)(v > 255 ? 255 : v);
            }
        }
    }
    free(acc);
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&sb);
    PyBuffer_Release(&ob);
    return ret;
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
