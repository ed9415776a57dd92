/* What the sources of the one compiled module `detector._native` share (see _native.c). */
#ifndef TANGLE_VIZ_NATIVE_H
#define TANGLE_VIZ_NATIVE_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>

static inline int check_size(Py_buffer *b, Py_ssize_t n, const char *what)
{
    if (b->len != n) {
        PyErr_Format(PyExc_ValueError, "%s: %zd bytes, expected %zd", what, b->len, n);
        return -1;
    }
    return 0;
}

PyObject *zhang_suen(PyObject *self, PyObject *args);
PyObject *remove_staircases(PyObject *self, PyObject *args);
PyObject *compass_histograms(PyObject *self, PyObject *args);
PyObject *compass_binaries(PyObject *self, PyObject *args);
PyObject *colour_index(PyObject *self, PyObject *args);
PyObject *foreground_distance_indexed(PyObject *self, PyObject *args);
PyObject *quad_sum_rows(PyObject *self, PyObject *args);
PyObject *fit_patches(PyObject *self, PyObject *args);
PyObject *decide_windows(PyObject *self, PyObject *args);

#endif
