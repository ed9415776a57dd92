/* The skeleton's pixel loops in C (`detector/strands/skeleton.py`: zhang_suen,
 * remove_staircases): the same pixels as the numpy code beside them. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_native.h"

/* 8-neighbourhood, clockwise from north (detector.strands_skeleton.RING): bit k of a code. */
static const int RING_DY[8] = {-1, -1, 0, 1, 1, 1, 0, -1};
static const int RING_DX[8] = {0, 1, 1, 1, 0, -1, -1, -1};

static inline unsigned code_at(const uint8_t *p, const Py_ssize_t *off)
{
    unsigned c = 0;
    for (int k = 0; k < 8; k++)
        c |= (unsigned)(p[off[k]] != 0) << k;
    return c;
}

/* --- Zhang-Suen thinning ---------------------------------------------------------------------
 * zhang_suen(img, h, w, table1, table2, max_iterations): thin img (h x w uint8 0/1 with a
 * zero frame: its first and last rows and columns are 0) in place. Each subiteration drops
 * the pixels its table marks, all codes read first (the parallel rule). A pixel is looked at
 * again by a table only after a neighbour went, as in strands_skeleton.zhang_suen. */
PyObject *zhang_suen(PyObject *self, PyObject *args)
{
    Py_buffer img, t1, t2;
    Py_ssize_t h, w;
    int max_iter;
    if (!PyArg_ParseTuple(args, "w*nny*y*i", &img, &h, &w, &t1, &t2, &max_iter))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = h * w;
    Py_ssize_t *list[2] = {NULL, NULL}, *drop = NULL;
    uint8_t *listed = NULL; /* bit t: pixel is on table t's list */
    uint8_t *code = NULL;
    if (check_size(&img, n, "image") || check_size(&t1, 256, "table 1") || check_size(&t2, 256, "table 2"))
        goto done;
    uint8_t *px = img.buf;
    const uint8_t *tables[2] = {t1.buf, t2.buf};
    Py_ssize_t off[8];
    for (int k = 0; k < 8; k++)
        off[k] = RING_DY[k] * w + RING_DX[k];
    Py_ssize_t count[2] = {0, 0};
    list[0] = malloc(sizeof(Py_ssize_t) * (n ? n : 1));
    list[1] = malloc(sizeof(Py_ssize_t) * (n ? n : 1));
    drop = malloc(sizeof(Py_ssize_t) * (n ? n : 1));
    listed = calloc(n ? n : 1, 1);
    code = calloc(n ? n : 1, 1);
    if (!list[0] || !list[1] || !drop || !listed || !code) {
        PyErr_NoMemory();
        goto done;
    }
    /* every set pixel's neighbourhood code, kept up to date as pixels go (a pixel's code then
     * costs one read); at first the set pixels with a background neighbour are listed: one with
     * all eight set never goes (a table wants at most six) until a neighbour has gone */
    for (Py_ssize_t y = 1; y < h - 1; y++)
        for (Py_ssize_t x = 1; x < w - 1; x++) {
            Py_ssize_t i = y * w + x;
            if (!px[i])
                continue;
            code[i] = (uint8_t)code_at(px + i, off);
            if (code[i] != 255) {
                list[0][count[0]++] = i;
                list[1][count[1]++] = i;
                listed[i] = 3;
            }
        }
    for (int it = 0; it < max_iter; it++) {
        int changed = 0;
        for (int t = 0; t < 2; t++) {
            Py_ssize_t nd = 0;
            const uint8_t *table = tables[t];
            uint8_t bit = (uint8_t)(1u << t);
            for (Py_ssize_t j = 0; j < count[t]; j++) {
                Py_ssize_t i = list[t][j];
                listed[i] &= (uint8_t)~bit;
                if (px[i] && table[code[i]])
                    drop[nd++] = i;
            }
            count[t] = 0;
            if (!nd)
                continue;
            changed = 1;
            for (Py_ssize_t j = 0; j < nd; j++)
                px[drop[j]] = 0;
            for (Py_ssize_t j = 0; j < nd; j++)
                for (int k = 0; k < 8; k++) {
                    Py_ssize_t q = drop[j] + off[k];
                    if (!px[q])
                        continue;
                    code[q] &= (uint8_t)~(1u << ((k + 4) & 7)); /* q sees the dropped pixel opposite */
                    for (int u = 0; u < 2; u++)
                        if (!(listed[q] & (1u << u))) {
                            listed[q] |= (uint8_t)(1u << u);
                            list[u][count[u]++] = q;
                        }
                }
        }
        if (!changed)
            break;
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(list[0]);
    free(list[1]);
    free(drop);
    free(listed);
    free(code);
    PyBuffer_Release(&img);
    PyBuffer_Release(&t1);
    PyBuffer_Release(&t2);
    return ret;
}

/* remove_staircases(img, h, w, drop_table): the pixels whose code drop_table marks, found
 * before any goes, then in raster order each dropped if its code (read now) is still marked.
 * img as for zhang_suen. */
PyObject *remove_staircases(PyObject *self, PyObject *args)
{
    Py_buffer img, tb;
    Py_ssize_t h, w;
    if (!PyArg_ParseTuple(args, "w*nny*", &img, &h, &w, &tb))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = h * w, nc = 0;
    Py_ssize_t *cand = NULL;
    if (check_size(&img, n, "image") || check_size(&tb, 256, "table"))
        goto done;
    uint8_t *px = img.buf;
    const uint8_t *table = tb.buf;
    Py_ssize_t off[8];
    for (int k = 0; k < 8; k++)
        off[k] = RING_DY[k] * w + RING_DX[k];
    cand = malloc(sizeof(Py_ssize_t) * (n ? n : 1));
    if (!cand) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t y = 1; y < h - 1; y++)
        for (Py_ssize_t x = 1; x < w - 1; x++) {
            Py_ssize_t i = y * w + x;
            if (px[i] && table[code_at(px + i, off)])
                cand[nc++] = i;
        }
    for (Py_ssize_t j = 0; j < nc; j++)
        if (table[code_at(px + cand[j], off)])
            px[cand[j]] = 0;
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(cand);
    PyBuffer_Release(&img);
    PyBuffer_Release(&tb);
    return ret;
}
