/* The windows' Euler sums in C (`detector/paper/patches.py`: component_bound). */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "_native.h"

/* --- Euler numbers of windows ------------------------------------------------------------------
 * quad_sum_rows(bin, n_pass, h, w, table, rows, n_rows, out): for each of the n_pass images
 * (h x w uint8), the summed-area table of table[code] over its 2x2 quads (code = a + 2b + 4c
 * + 8d of the quad a b / c d, made with saturating adds as patches.component_bound makes it
 * with cv2.add; the table cv2.integral's sum of cv2.LUT's (h-1) x (w-1) image), written only
 * at the rows `rows` (int64, increasing, each < h): out[p][i][x] = the table at (rows[i], x),
 * int32, n_pass x n_rows x w. One pass over each image, one row of column sums kept; the
 * empty quads, most of an edge image, are counted by their number. */
static inline unsigned sat_add(unsigned a, unsigned b)
{
    unsigned s = a + b;
    return s > 255 ? 255 : s;
}

PyObject *quad_sum_rows(PyObject *self, PyObject *args)
{
    Py_buffer bb, tb, rb, ob;
    Py_ssize_t n_pass, h, w, n_rows;
    if (!PyArg_ParseTuple(args, "y*nnny*y*nw*", &bb, &n_pass, &h, &w, &tb, &rb, &n_rows, &ob))
        return NULL;
    PyObject *ret = NULL;
    int64_t *colsum = NULL;
    if (check_size(&bb, n_pass * h * w, "images") || check_size(&tb, 256, "table") ||
        check_size(&rb, n_rows * (Py_ssize_t)sizeof(int64_t), "rows") ||
        check_size(&ob, n_pass * n_rows * w * (Py_ssize_t)sizeof(int32_t), "out"))
        goto done;
    const int64_t *rows = rb.buf;
    for (Py_ssize_t i = 0; i < n_rows; i++) {
        if (rows[i] < 0 || rows[i] >= h || (i && rows[i] <= rows[i - 1])) {
            PyErr_SetString(PyExc_ValueError, "rows: must increase, each in [0, h)");
            goto done;
        }
    }
    colsum = malloc(sizeof(int64_t) * (w ? w : 1));
    if (!colsum) {
        PyErr_NoMemory();
        goto done;
    }
    const uint8_t *table = tb.buf;
    const int64_t empty = table[0];
    for (Py_ssize_t p = 0; p < n_pass; p++) {
        const uint8_t *img = (const uint8_t *)bb.buf + p * h * w;
        int32_t *out = (int32_t *)ob.buf + p * n_rows * w;
        memset(colsum, 0, sizeof(int64_t) * (w ? w : 1));
        Py_ssize_t next = 0;
        for (Py_ssize_t y = 0; y < h && next < n_rows; y++) {
            if (rows[next] == y) { /* the table's row y: quads of rows 0..y-1 */
                int32_t *o = out + next * w;
                int64_t acc = 0;
                o[0] = 0;
                for (Py_ssize_t x = 1; x < w; x++) {
                    acc += colsum[x - 1];
                    o[x] = (int32_t)(acc + empty * (int64_t)x * y); /* every quad's table[0] */
                }
                next++;
            }
            if (y + 1 < h) {
                const uint8_t *a = img + y * w, *c = a + w;
                Py_ssize_t x = 0;
                while (x + 1 < w) {
                    /* an empty quad adds only table[0]: skip runs of them eight at a time */
                    if (x + 9 <= w) {
                        uint64_t ua, uc;
                        memcpy(&ua, a + x, 8);
                        memcpy(&uc, c + x, 8);
                        if (!(ua | uc | a[x + 8] | c[x + 8])) {
                            x += 8;
                            continue;
                        }
                    }
                    unsigned top = sat_add(a[x], sat_add(a[x + 1], a[x + 1]));
                    unsigned bot = sat_add(c[x], sat_add(c[x + 1], c[x + 1]));
                    unsigned bot4 = sat_add(bot, bot);
                    colsum[x] += (int64_t)table[sat_add(top, sat_add(bot4, bot4))] - empty;
                    x++;
                }
            }
        }
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(colsum);
    PyBuffer_Release(&bb);
    PyBuffer_Release(&tb);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&ob);
    return ret;
}
