/* The compass edge maps' histograms and thresholded binaries in C (`detector/common/otsu.py`:
 * edge_histograms, thresholded_edge_maps): the same values as the numpy/OpenCV code beside them. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_native.h"

/* --- compass edge maps ------------------------------------------------------------------------
 * Four 3x3 correlations r_d (masks N, NE, E, SE; int32 coefficients, row-major) of an 8-bit
 * image with its border replicated, as cv2.filter2D(..., BORDER_REPLICATE) computes them.
 * The map of mask d is floor(max(r_d, 0) / 4), that of its opposite floor(max(-r_d, 0) / 4)
 * (compass.edge_maps). Rows are done in bands, so that nothing of a whole image's size but the
 * output is written. */

/* one row of the four responses: rows a (above), b, c (below) of a padded row (w + 2), in
 * int16 (|r| <= 1020), whose multiplications vectorise on every x86-64 (int32's do not) */
static const int16_t ROBINSON[36] = {-1, -2, -1, 0, 0, 0, 1, 2, 1,   /* N */
                                      0, -1, -2, 1, 0, -1, 2, 1, 0,   /* NE */
                                      1, 0, -1, 2, 0, -2, 1, 0, -1,   /* E */
                                      2, 1, 0, 1, 0, -1, 0, -1, -2};  /* SE */

static void responses_row(const int16_t *a, const int16_t *b, const int16_t *c, Py_ssize_t w,
                          const int16_t *m, int16_t *r /* 4 x w */)
{
    if (!memcmp(m, ROBINSON, sizeof ROBINSON)) { /* compass.MASKS: the same sums, zero terms left out */
        int16_t *restrict n = r, *restrict ne = r + w, *restrict e = r + 2 * w, *restrict se = r + 3 * w;
        for (Py_ssize_t x = 0; x < w; x++) {
            n[x] = (int16_t)((c[x] + 2 * c[x + 1] + c[x + 2]) - (a[x] + 2 * a[x + 1] + a[x + 2]));
            ne[x] = (int16_t)((b[x] + 2 * c[x] + c[x + 1]) - (a[x + 1] + 2 * a[x + 2] + b[x + 2]));
            e[x] = (int16_t)((a[x] + 2 * b[x] + c[x]) - (a[x + 2] + 2 * b[x + 2] + c[x + 2]));
            se[x] = (int16_t)((2 * a[x] + a[x + 1] + b[x]) - (b[x + 2] + c[x + 1] + 2 * c[x + 2]));
        }
        return;
    }
    for (int d = 0; d < 4; d++) {
        const int16_t *k = m + 9 * d;
        const int16_t k0 = k[0], k1 = k[1], k2 = k[2], k3 = k[3], k4 = k[4], k5 = k[5], k6 = k[6], k7 = k[7],
                      k8 = k[8];
        int16_t *restrict out = r + d * w;
        for (Py_ssize_t x = 0; x < w; x++)
            out[x] = (int16_t)(k0 * a[x] + k1 * a[x + 1] + k2 * a[x + 2] + k3 * b[x] + k4 * b[x + 1] +
                               k5 * b[x + 2] + k6 * c[x] + k7 * c[x + 1] + k8 * c[x + 2]);
    }
}

static void pad_row(const uint8_t *src, Py_ssize_t w, int16_t *dst)
{
    dst[0] = src[0];
    for (Py_ssize_t x = 0; x < w; x++)
        dst[x + 1] = src[x];
    dst[w + 1] = src[w - 1];
}

/* Calls fn(ctx, y, r) for every image row y with its four response rows r (4 x w int16). */
typedef void (*row_fn)(void *ctx, Py_ssize_t y, const int16_t *r, Py_ssize_t w);

static int for_each_row(const uint8_t *g, Py_ssize_t h, Py_ssize_t w, const int32_t *m32, Py_ssize_t y0,
                        Py_ssize_t y1, Py_ssize_t x0, Py_ssize_t x1, row_fn fn, void *ctx)
{
    int16_t *pad = malloc(sizeof(int16_t) * (size_t)(w + 2) * 3);
    int16_t *r = malloc(sizeof(int16_t) * 4 * (size_t)w);
    if (!pad || !r) {
        free(pad);
        free(r);
        PyErr_NoMemory();
        return -1;
    }
    int16_t m[36];
    for (int i = 0; i < 36; i++)
        m[i] = (int16_t)m32[i];
    Py_ssize_t cw = x1 - x0; /* the columns wanted; their neighbours come from the full row */
    /* three padded rows, reused as the window moves down: slot of image row yy is yy mod 3 */
    Py_ssize_t have[3] = {-1, -1, -1};
    for (Py_ssize_t y = y0; y < y1; y++) {
        Py_ssize_t ys[3] = {y > 0 ? y - 1 : 0, y, y < h - 1 ? y + 1 : h - 1};
        const int16_t *rows[3];
        for (int i = 0; i < 3; i++) {
            int slot = (int)(ys[i] % 3);
            if (have[slot] != ys[i]) {
                pad_row(g + ys[i] * w, w, pad + slot * (w + 2));
                have[slot] = ys[i];
            }
            rows[i] = pad + slot * (w + 2) + x0;
        }
        responses_row(rows[0], rows[1], rows[2], cw, m, r);
        fn(ctx, y, r, cw);
    }
    free(pad);
    free(r);
    return 0;
}

typedef struct {
    int64_t *hist; /* 8 x 256, in compass.DIRECTIONS order: N NE E SE S SW W NW */
    uint8_t *edge; /* scratch: a row's marks */
} hist_ctx;

static void hist_row(void *vctx, Py_ssize_t y, const int16_t *r, Py_ssize_t w)
{
    hist_ctx *c = vctx;
    int64_t *hist = c->hist;
    uint8_t *edge = c->edge; /* w + 32 bytes, the tail past w kept 0 */
    for (int d = 0; d < 4; d++) {
        const int16_t *restrict rd = r + d * w;
        int64_t *pos = hist + 256 * d, *neg = hist + 256 * (d + 4);
        /* most responses are in -3..3 (level 0 of both maps): mark the others in one
         * vectorised pass, then count only in runs of 32 that hold a mark */
        for (Py_ssize_t x = 0; x < w; x++)
            edge[x] = (uint16_t)(rd[x] + 3) > 6;
        for (Py_ssize_t x0 = 0; x0 < w; x0 += 32) {
            uint64_t any = 0, word;
            for (int k = 0; k < 4; k++) {
                memcpy(&word, edge + x0 + 8 * k, 8);
                any |= word;
            }
            if (!any)
                continue;
            Py_ssize_t x1 = x0 + 32 < w ? x0 + 32 : w;
            for (Py_ssize_t x = x0; x < x1; x++) {
                int v = rd[x];
                if (v >= 4)
                    pos[v >> 2]++;
                else if (v <= -4)
                    neg[(-v) >> 2]++;
            }
        }
    }
}

static int parse_masks(Py_buffer *mb)
{
    if (check_size(mb, 4 * 9 * (Py_ssize_t)sizeof(int32_t), "masks"))
        return -1;
    /* the maps' levels are |r| / 4 <= 255: the weights of either sign may sum to 4 at most */
    const int32_t *m = mb->buf;
    for (int d = 0; d < 4; d++) {
        int32_t pos = 0, neg = 0;
        for (int i = 0; i < 9; i++) {
            if (m[9 * d + i] > 0)
                pos += m[9 * d + i];
            else
                neg += m[9 * d + i];
        }
        if (pos > 4 || neg < -4) {
            PyErr_SetString(PyExc_ValueError, "masks: the weights of each sign must sum to at most 4");
            return -1;
        }
    }
    return 0;
}

/* compass_histograms(gray, h, w, masks, hist): the 256-level histograms of the eight edge maps
 * added to hist (8 x 256 int64), level 0 left out (it is what the other levels leave). */
PyObject *compass_histograms(PyObject *self, PyObject *args)
{
    Py_buffer g, mb, hb;
    Py_ssize_t h, w;
    if (!PyArg_ParseTuple(args, "y*nny*w*", &g, &h, &w, &mb, &hb))
        return NULL;
    PyObject *ret = NULL;
    if (check_size(&g, h * w, "image") || parse_masks(&mb) || check_size(&hb, 8 * 256 * sizeof(int64_t), "hist"))
        goto done;
    hist_ctx ctx = {hb.buf, calloc((size_t)w + 32, 1)};
    if (!ctx.edge) {
        PyErr_NoMemory();
        goto done;
    }
    int failed = h > 0 && w > 0 && for_each_row(g.buf, h, w, mb.buf, 0, h, 0, w, hist_row, &ctx);
    free(ctx.edge);
    if (failed)
        goto done;
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&g);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&hb);
    return ret;
}

typedef struct {
    uint8_t *out; /* 8 x h x w */
    Py_ssize_t h, w, x0;
    int32_t lo[8]; /* map >= t  <=>  r >= 4 t (positive) or -r >= 4 t (opposite); t > 255: never */
} bin_ctx;

static void bin_row(void *vctx, Py_ssize_t y, const int16_t *r, Py_ssize_t cw)
{
    bin_ctx *c = vctx;
    Py_ssize_t plane = c->h * c->w;
    for (int d = 0; d < 4; d++) {
        const int16_t *restrict rd = r + d * cw;
        uint8_t *restrict pos = c->out + d * plane + y * c->w + c->x0;
        uint8_t *restrict neg = c->out + (d + 4) * plane + y * c->w + c->x0;
        int16_t lp = (int16_t)c->lo[d], ln = (int16_t)-c->lo[d + 4];
        for (Py_ssize_t x = 0; x < cw; x++) {
            pos[x] = rd[x] >= lp;
            neg[x] = rd[x] <= ln;
        }
    }
}

/* compass_binaries(gray, h, w, masks, thresholds, out, x0, y0, x1, y1): out[p, y, x] = 1 where
 * edge map p is >= thresholds[p] (int32; 1..255, or 256 and above for none), else 0, for the
 * pixels of the box [x0, x1) x [y0, y1); out (8 x h x w uint8) is left as it is elsewhere. */
PyObject *compass_binaries(PyObject *self, PyObject *args)
{
    Py_buffer g, mb, tb, ob;
    Py_ssize_t h, w, x0, y0, x1, y1;
    if (!PyArg_ParseTuple(args, "y*nny*y*w*nnnn", &g, &h, &w, &mb, &tb, &ob, &x0, &y0, &x1, &y1))
        return NULL;
    PyObject *ret = NULL;
    if (check_size(&g, h * w, "image") || parse_masks(&mb) || check_size(&tb, 8 * sizeof(int32_t), "thresholds") ||
        check_size(&ob, 8 * h * w, "out"))
        goto done;
    if (x0 < 0 || y0 < 0 || x1 > w || y1 > h) {
        PyErr_SetString(PyExc_ValueError, "box outside the image");
        goto done;
    }
    bin_ctx ctx = {ob.buf, h, w, x0, {0}};
    const int32_t *t = tb.buf;
    for (int p = 0; p < 8; p++) {
        if (t[p] < 1) {
            PyErr_SetString(PyExc_ValueError, "thresholds must be at least 1");
            goto done;
        }
        ctx.lo[p] = t[p] > 256 ? 4 * 256 + 4 : 4 * t[p];
    }
    if (x1 > x0 && y1 > y0 && for_each_row(g.buf, h, w, mb.buf, y0, y1, x0, x1, bin_row, &ctx))
        goto done;
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&g);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&ob);
    return ret;
}
