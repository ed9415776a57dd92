/* The compiled module `detector._native`: its table only. Each kernel sits beside the Python
 * it speeds up, with the numpy code that gives the same results when it is not built
 * (`detector.workspace`; the tests compare each pair):
 *
 *   common/_otsu.c      compass_histograms, compass_binaries   (common/otsu.py)
 *   common/_color.c     colour_index                           (common/color.py)
 *   paper/_patches.c    quad_sum_rows                          (paper/patches.py)
 *   paper/_curves.c     fit_patches, decide_windows            (paper/batch_fit.py, batch_decide.py)
 *   strands/_mask.c     foreground_distance_indexed            (strands/mask.py)
 *   strands/_skeleton.c zhang_suen, remove_staircases          (strands/skeleton.py)
 *
 * Arrays come in through the buffer protocol (C-contiguous, checked by the Python wrappers),
 * so no numpy headers are needed to build this. Tables (Zhang-Suen's, the compass masks) are
 * passed in from Python: they are defined once, there. */

#include "_native.h"

static PyMethodDef methods[] = {
    {"zhang_suen", zhang_suen, METH_VARARGS, "Zhang-Suen thinning in place (see strands_skeleton)."},
    {"remove_staircases", remove_staircases, METH_VARARGS, "Staircase corners removed in place."},
    {"compass_histograms", compass_histograms, METH_VARARGS, "Histograms of the eight compass edge maps."},
    {"compass_binaries", compass_binaries, METH_VARARGS, "Thresholded compass edge maps in a box."},
    {"colour_index", colour_index, METH_VARARGS, "Each pixel's distinct colour, and those colours."},
    {"foreground_distance_indexed", foreground_distance_indexed, METH_VARARGS, "Weighted Lab distance from colour tables, float32."},
    {"quad_sum_rows", quad_sum_rows, METH_VARARGS, "Rows of the summed-area tables of 2x2 quad codes."},
    {"fit_patches", fit_patches, METH_VARARGS, "Polynomial fits of many patches (see batch_fit)."},
    {"decide_windows", decide_windows, METH_VARARGS, "Section VI's decision for many windows (see batch_decide)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "detector._native", NULL, -1, methods};

PyMODINIT_FUNC PyInit__native(void)
{
    return PyModule_Create(&module);
}
