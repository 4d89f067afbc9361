/* vibscreen._native: the one-step path's arithmetic in C.
 *
 * Two pieces of the FMU's step taken alone (inputs changing every step), where CPython
 * spends most of a step on object and call overhead rather than arithmetic:
 *
 * - StrokeWindowCore: the stroke window's state and update (stroke_window.PyStrokeWindow's
 *   add, trim, running sums and the pass for the extremes), the same rules written in the
 *   same order of operations as the Python class, which stays as its readable statement
 *   and the fallback where this module was not built (tests compare the two);
 * - linear_substeps and newton_substeps: integrators.Integrator._linear_substeps and
 *   _newton_substeps (with model.ScreenModel.internal_force), the Newmark substeps in
 *   plain floats, the same expressions in the same order (bitwise the Python result:
 *   compiled with -ffp-contract=off, no fused multiply-adds; libm's cos, sin and atan2,
 *   which CPython's math module calls too). One difference: where a Newton iterate's
 *   theta overflows to inf, math.cos raises ValueError in Python; here the residual
 *   turns NaN and the caller raises DivergenceError, as for any non-finite residual.
 *
 * Built by setup.py (the library) and by build_fmu.py (the FMU's resources).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define TWO_PI (2.0 * M_PI)

typedef struct {
    PyObject_HEAD
    double *phase;          /* [first, end) kept samples' phases */
    double *pts;            /* 4 per sample: A.x, A.y, B.x, B.y */
    Py_ssize_t size;        /* capacity in samples */
    Py_ssize_t first, lo, end;
    double centre[4];
    double sums[10];        /* x, y, xx, xy, yy of A then of B, about centre, over [lo, end) */
    long since_resum;
    double strokes[3];
    /* rules, from stroke_window.py */
    Py_ssize_t cap;
    double keep_rad;
    Py_ssize_t min_samples;
    long resum_every;
} Window;

static int window_reserve(Window *w, Py_ssize_t size)
{
    double *ph = PyMem_Realloc(w->phase, (size_t)size * sizeof(double));
    if (ph == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    w->phase = ph;
    double *pts = PyMem_Realloc(w->pts, (size_t)size * 4 * sizeof(double));
    if (pts == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    w->pts = pts;
    w->size = size;
    return 0;
}

static void window_clear(Window *w)
{
    w->first = w->lo = w->end = 0;
    memset(w->centre, 0, sizeof w->centre);
    memset(w->sums, 0, sizeof w->sums);
    w->since_resum = 0;
    memset(w->strokes, 0, sizeof w->strokes);
}

/* Move the window to the start of the buffers, growing them if half would not hold the
 * window and k more samples: amortised O(1) per sample (PyStrokeWindow._make_room). */
static int window_make_room(Window *w, Py_ssize_t k)
{
    Py_ssize_t f = w->first, n = w->end - w->first;
    if (f > 0) {
        memmove(w->phase, w->phase + f, (size_t)n * sizeof(double));
        memmove(w->pts, w->pts + 4 * f, (size_t)n * 4 * sizeof(double));
        w->lo -= f;
        w->first = 0;
        w->end = n;
    }
    if (2 * (n + k) > w->size) {
        Py_ssize_t size = 2 * w->size > 2 * (n + k) ? 2 * w->size : 2 * (n + k);
        return window_reserve(w, size);
    }
    return 0;
}

static void window_resum(Window *w)
{
    Py_ssize_t lo = w->lo, end = w->end, n = end - lo;
    double c[4] = {0.0, 0.0, 0.0, 0.0};
    for (Py_ssize_t i = lo; i < end; i++)
        for (int j = 0; j < 4; j++)
            c[j] += w->pts[4 * i + j];
    for (int j = 0; j < 4; j++)
        c[j] /= (double)n;
    double s[10] = {0.0};
    for (Py_ssize_t i = lo; i < end; i++) {
        const double *p = w->pts + 4 * i;
        double x0 = p[0] - c[0], y0 = p[1] - c[1], x1 = p[2] - c[2], y1 = p[3] - c[3];
        s[0] += x0; s[1] += y0; s[2] += x0 * x0; s[3] += x0 * y0; s[4] += y0 * y0;
        s[5] += x1; s[6] += y1; s[7] += x1 * x1; s[8] += x1 * y1; s[9] += y1 * y1;
    }
    memcpy(w->centre, c, sizeof c);
    memcpy(w->sums, s, sizeof s);
    w->since_resum = 0;
}

/* PyStrokeWindow._trim: drop what the window no longer keeps, move lo to the last whole
 * period, add the samples [entered_from, end) to the sums and take out those that left. */
static void window_trim(Window *w, Py_ssize_t entered_from)
{
    const double *ph = w->phase;
    Py_ssize_t end = w->end;
    double last = ph[end - 1];
    double keep_from = last - w->keep_rad;
    Py_ssize_t first = w->first;
    while (first + 1 < end && ph[first + 1] < keep_from)
        first++;
    if (first < end - w->cap)
        first = end - w->cap;
    w->first = first;
    double period_from = last - TWO_PI;
    Py_ssize_t old_lo = w->lo;
    Py_ssize_t lo = old_lo > first ? old_lo : first;
    while (ph[lo] < period_from)
        lo++;
    w->lo = lo;
    const double cx0 = w->centre[0], cy0 = w->centre[1], cx1 = w->centre[2], cy1 = w->centre[3];
    double *s = w->sums;
    double sx0 = s[0], sy0 = s[1], sxx0 = s[2], sxy0 = s[3], syy0 = s[4];
    double sx1 = s[5], sy1 = s[6], sxx1 = s[7], sxy1 = s[8], syy1 = s[9];
    for (Py_ssize_t i = entered_from; i < end; i++) {
        const double *p = w->pts + 4 * i;
        double x0 = p[0] - cx0, y0 = p[1] - cy0, x1 = p[2] - cx1, y1 = p[3] - cy1;
        sx0 += x0; sy0 += y0; sxx0 += x0 * x0; sxy0 += x0 * y0; syy0 += y0 * y0;
        sx1 += x1; sy1 += y1; sxx1 += x1 * x1; sxy1 += x1 * y1; syy1 += y1 * y1;
    }
    for (Py_ssize_t i = old_lo; i < lo; i++) {
        const double *p = w->pts + 4 * i;
        double x0 = p[0] - cx0, y0 = p[1] - cy0, x1 = p[2] - cx1, y1 = p[3] - cy1;
        sx0 -= x0; sy0 -= y0; sxx0 -= x0 * x0; sxy0 -= x0 * y0; syy0 -= y0 * y0;
        sx1 -= x1; sy1 -= y1; sxx1 -= x1 * x1; sxy1 -= x1 * y1; syy1 -= y1 * y1;
    }
    s[0] = sx0; s[1] = sy0; s[2] = sxx0; s[3] = sxy0; s[4] = syy0;
    s[5] = sx1; s[6] = sy1; s[7] = sxx1; s[8] = sxy1; s[9] = syy1;
}

static int window_full(const Window *w)
{
    Py_ssize_t n = w->end - w->first;
    return n >= w->min_samples && w->phase[w->end - 1] - w->phase[w->first] >= TWO_PI;
}

/* orbit.parabola_vertex */
static double parabola_vertex(double ym, double y0, double yp)
{
    double curv = ym - 2.0 * y0 + yp;
    /* pow, as Python's ** 2 computes it */
    return curv != 0.0 ? y0 - 0.125 * pow(yp - ym, 2.0) / curv : y0;
}

/* orbit.edge_extreme */
static double edge_extreme(double y0, double y1, double y2, double sign)
{
    double z0 = sign * y0, z1 = sign * y1, z2 = sign * y2;
    double c = z0 - 2.0 * z1 + z2;
    double b = 0.5 * (3.0 * z0 - 4.0 * z1 + z2);
    double t = z0 + b + 0.5 * c;
    double best = t > z0 ? t : z0;          /* Python's max keeps the first of equals */
    if (c < 0.0 && fabs(b) < -c) {
        double v = z0 - 0.5 * b * b / c;
        if (v > best)
            best = v;
    }
    return sign * best;
}

/* Python's float %: the result takes the divisor's sign. */
static double py_mod(double a, double m)
{
    double r = fmod(a, m);
    if (r != 0.0) {
        if ((m < 0.0) != (r < 0.0))
            r += m;
    } else {
        r = copysign(0.0, m);
    }
    return r;
}

/* A sample's value in column j of the pass: its projection on A's axis (j = 0) or B's
 * (1), negated for the minima's columns (2, 3). */
static double column_value(const double *q, int j, double ua, double va, double ub, double vb)
{
    double v = (j & 1) ? q[2] * ub + q[3] * vb : q[0] * ua + q[1] * va;
    return (j & 2) ? -v : v;
}

/* PyStrokeWindow._compute: strokes of both supports and the direction at A. */
static void window_compute(Window *w, double out[3])
{
    Py_ssize_t lo = w->lo, end = w->end, n = end - lo;
    if (n < 3) {
        out[0] = out[1] = out[2] = 0.0;
        return;
    }
    const double *s = w->sums;
    double inv = 1.0 / (double)n;
    double angle_a = 0.5 * atan2(2.0 * (s[3] - s[0] * s[1] * inv),
                                 (s[2] - s[0] * s[0] * inv) - (s[4] - s[1] * s[1] * inv));
    double angle_b = 0.5 * atan2(2.0 * (s[8] - s[5] * s[6] * inv),
                                 (s[7] - s[5] * s[5] * inv) - (s[9] - s[6] * s[6] * inv));
    double ua = cos(angle_a), va = sin(angle_a), ub = cos(angle_b), vb = sin(angle_b);
    /* Columns as the Python class has them: projection on A's axis, on B's, and their
     * negatives (maxima of the negatives are the minima), about the origin. */
    const double *p = w->pts + 4 * lo;
    double best[4];
    Py_ssize_t k[4] = {0, 0, 0, 0};
    {
        double pa = p[0] * ua + p[1] * va, pb = p[2] * ub + p[3] * vb;
        best[0] = pa; best[1] = pb; best[2] = -pa; best[3] = -pb;
    }
    for (Py_ssize_t i = 1; i < n; i++) {
        const double *q = p + 4 * i;
        double pa = q[0] * ua + q[1] * va, pb = q[2] * ub + q[3] * vb;
        /* first occurrence of the largest, as numpy's argmax */
        if (pa > best[0]) { best[0] = pa; k[0] = i; }
        if (pb > best[1]) { best[1] = pb; k[1] = i; }
        if (-pa > best[2]) { best[2] = -pa; k[2] = i; }
        if (-pb > best[3]) { best[3] = -pb; k[3] = i; }
    }
    double ext[4];
    Py_ssize_t last = n - 1;
    for (int j = 0; j < 4; j++) {
        Py_ssize_t kj = k[j];
        Py_ssize_t c = (0 < kj && kj < last) ? kj : (kj == 0 ? 1 : last - 1);
        double y[3];
        for (int r = 0; r < 3; r++) {
            y[r] = column_value(p + 4 * (c - 1 + r), j, ua, va, ub, vb);
        }
        if (kj == c) {
            ext[j] = parabola_vertex(y[0], y[1], y[2]);
            continue;
        }
        /* an extreme at an edge of the period: orbit.refined_extreme's edge rules, with
         * the sample before the period where the window keeps it */
        Py_ssize_t kk = kj - c + 1;      /* 0 or 2 */
        if (kk == 0 && lo > w->first) {
            double before = column_value(p - 4, j, ua, va, ub, vb);
            if (y[0] - before >= 0.0) {
                ext[j] = parabola_vertex(before, y[0], y[1]);
                continue;
            }
        }
        ext[j] = kk == 0 ? edge_extreme(y[0], y[1], y[2], 1.0)
                         : edge_extreme(y[2], y[1], y[0], 1.0);
    }
    out[0] = ext[0] + ext[2];
    out[1] = ext[1] + ext[3];
    out[2] = py_mod(angle_a, M_PI);
}

/* The items of a sequence argument as a tuple we hold (new reference): a list's items
 * could change under us while a number's __float__ runs; a tuple's cannot. */
static PyObject *as_tuple(PyObject *obj, const char *what)
{
    if (PyTuple_Check(obj)) {
        Py_INCREF(obj);
        return obj;
    }
    PyObject *t = PySequence_Tuple(obj);
    if (t == NULL && PyErr_ExceptionMatches(PyExc_TypeError))
        PyErr_SetString(PyExc_TypeError, what);
    return t;
}

static int read_doubles(PyObject *obj, double *out, Py_ssize_t n, const char *what)
{
    PyObject *seq = as_tuple(obj, what);
    if (seq == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_ValueError, "%s has %zd numbers: expected %zd", what,
                     PySequence_Fast_GET_SIZE(seq), n);
        Py_DECREF(seq);
        return -1;
    }
    PyObject **it = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(it[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

/* PySequence_Fast of two arguments (new references), or -1 with neither held */
static int fast_pair(PyObject *a, PyObject *b, const char *what_a, const char *what_b,
                     PyObject **fa, PyObject **fb)
{
    *fa = as_tuple(a, what_a);
    if (*fa == NULL)
        return -1;
    *fb = as_tuple(b, what_b);
    if (*fb == NULL) {
        Py_DECREF(*fa);
        return -1;
    }
    return 0;
}

static PyObject *Window_add(Window *w, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "add(phases, points) takes 2 arguments");
        return NULL;
    }
    if (w->cap == 0) {
        PyErr_SetString(PyExc_RuntimeError, "StrokeWindowCore was not initialised: construct "
                        "it with StrokeWindowCore(cap, keep_rad, min_samples, resum_every)");
        return NULL;
    }
    PyObject *phases, *points;
    if (fast_pair(args[0], args[1], "phases must be a sequence of numbers",
                  "points must be a sequence of samples", &phases, &points) < 0)
        return NULL;
    Py_ssize_t k = PySequence_Fast_GET_SIZE(phases);
    if (PySequence_Fast_GET_SIZE(points) != k) {
        PyErr_Format(PyExc_ValueError, "%zd phases but %zd points: expected one point per "
                     "phase", k, PySequence_Fast_GET_SIZE(points));
        goto fail;
    }
    if (k == 0)
        goto done;
    if (w->end + k > w->size && window_make_room(w, k) < 0)
        goto fail;
    Py_ssize_t end = w->end;
    PyObject **ph = PySequence_Fast_ITEMS(phases), **pt = PySequence_Fast_ITEMS(points);
    for (Py_ssize_t i = 0; i < k; i++) {
        double v = PyFloat_AsDouble(ph[i]);
        if (v == -1.0 && PyErr_Occurred())
            goto fail;
        if (read_doubles(pt[i], w->pts + 4 * (end + i), 4,
                         "a stroke window sample (A.x, A.y, B.x, B.y)") < 0)
            goto fail;
        w->phase[end + i] = v;
    }
    w->end = end + k;
    if (end == 0) {                    /* first samples: centre the sums on them */
        window_resum(w);
        window_trim(w, w->end);
    } else {
        window_trim(w, end);
    }
    w->since_resum += (long)k;
    if (w->since_resum >= w->resum_every)
        window_resum(w);
    if (window_full(w))
        window_compute(w, w->strokes);
    else
        w->strokes[0] = w->strokes[1] = w->strokes[2] = 0.0;
done:
    Py_DECREF(phases);
    Py_DECREF(points);
    Py_RETURN_NONE;
fail:
    Py_DECREF(phases);
    Py_DECREF(points);
    return NULL;
}

static PyObject *Window_strokes(Window *w, PyObject *Py_UNUSED(ignored))
{
    return Py_BuildValue("(ddd)", w->strokes[0], w->strokes[1], w->strokes[2]);
}

static PyObject *Window_full(Window *w, PyObject *Py_UNUSED(ignored))
{
    return PyBool_FromLong(w->end > w->first && window_full(w));
}

static PyObject *Window_clear(Window *w, PyObject *Py_UNUSED(ignored))
{
    window_clear(w);
    Py_RETURN_NONE;
}

static PyObject *list_of(const double *v, Py_ssize_t n)
{
    PyObject *out = PyList_New(n);
    if (out == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (f == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyList_SET_ITEM(out, i, f);
    }
    return out;
}

/* (phases, points as one flat list, lo - first, centre, sums, since_resum, strokes) */
static PyObject *Window_export(Window *w, PyObject *Py_UNUSED(ignored))
{
    Py_ssize_t f = w->first, n = w->end - w->first;
    PyObject *ph = list_of(w->phase + f, n), *pts = list_of(w->pts + 4 * f, 4 * n);
    PyObject *c = list_of(w->centre, 4), *s = list_of(w->sums, 10), *st = list_of(w->strokes, 3);
    PyObject *out = NULL;
    if (ph && pts && c && s && st)
        out = Py_BuildValue("(OOnOOlO)", ph, pts, w->lo - f, c, s, w->since_resum, st);
    Py_XDECREF(ph);
    Py_XDECREF(pts);
    Py_XDECREF(c);
    Py_XDECREF(s);
    Py_XDECREF(st);
    return out;
}

/* load(phases, points_flat, lo, centre, sums, since_resum, strokes): the inverse of export */
static PyObject *Window_load(Window *w, PyObject *args)
{
    PyObject *ph, *pts, *c, *s, *st;
    Py_ssize_t lo;
    long since;
    if (!PyArg_ParseTuple(args, "OOnOOlO", &ph, &pts, &lo, &c, &s, &since, &st))
        return NULL;
    Py_ssize_t n = PySequence_Length(ph);
    if (n < 0)
        return NULL;
    if (lo < 0 || (n > 0 && lo >= n) || (n == 0 && lo != 0)) {
        PyErr_Format(PyExc_ValueError, "stroke window lo = %zd is invalid: expected an index "
                     "into its %zd samples", lo, n);
        return NULL;
    }
    Py_ssize_t size = n * 2 > 256 ? n * 2 : 256;
    if (size > w->size && window_reserve(w, size) < 0)
        return NULL;
    double centre[4], sums[10], strokes[3];
    if (read_doubles(ph, w->phase, n, "the window's phases") < 0
            || read_doubles(pts, w->pts, 4 * n, "the window's points") < 0
            || read_doubles(c, centre, 4, "the window's centre") < 0
            || read_doubles(s, sums, 10, "the window's sums") < 0
            || read_doubles(st, strokes, 3, "the window's strokes") < 0) {
        window_clear(w);
        return NULL;
    }
    w->first = 0;
    w->lo = lo;
    w->end = n;
    memcpy(w->centre, centre, sizeof centre);
    memcpy(w->sums, sums, sizeof sums);
    w->since_resum = since;
    memcpy(w->strokes, strokes, sizeof strokes);
    Py_RETURN_NONE;
}

static int Window_init(Window *w, PyObject *args, PyObject *kwds)
{
    static char *kw[] = {"cap", "keep_rad", "min_samples", "resum_every", NULL};
    Py_ssize_t cap, min_samples;
    double keep_rad;
    long resum_every;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "ndnl", kw, &cap, &keep_rad, &min_samples,
                                     &resum_every))
        return -1;
    if (cap < 3 || min_samples < 3 || resum_every < 1 || !(keep_rad >= TWO_PI)) {
        /* PyErr_Format has no %g: the float goes in as an object */
        PyObject *k = PyFloat_FromDouble(keep_rad);
        if (k != NULL) {
            PyErr_Format(PyExc_ValueError, "stroke window rules cap = %zd, min_samples = %zd, "
                         "resum_every = %ld, keep_rad = %R are invalid: expected cap and "
                         "min_samples >= 3, resum_every >= 1, keep_rad >= 2 pi",
                         cap, min_samples, resum_every, k);
            Py_DECREF(k);
        }
        return -1;
    }
    w->cap = cap;
    w->keep_rad = keep_rad;
    w->min_samples = min_samples;
    w->resum_every = resum_every;
    if (w->size == 0 && window_reserve(w, 256) < 0)
        return -1;
    window_clear(w);
    return 0;
}

static void Window_dealloc(Window *w)
{
    PyMem_Free(w->phase);
    PyMem_Free(w->pts);
    Py_TYPE(w)->tp_free((PyObject *)w);
}

static PyMethodDef Window_methods[] = {
    {"add", (PyCFunction)(void (*)(void))Window_add, METH_FASTCALL,
     "add(phases, points): append samples (phases in rad; points as 4-sequences A.x, A.y, "
     "B.x, B.y in m) and update the strokes"},
    {"strokes", (PyCFunction)Window_strokes, METH_NOARGS,
     "(stroke_A, stroke_B in m, direction at A in rad), zeros before one period"},
    {"full", (PyCFunction)Window_full, METH_NOARGS, "whether the samples span a period"},
    {"clear", (PyCFunction)Window_clear, METH_NOARGS, "drop every sample"},
    {"export", (PyCFunction)Window_export, METH_NOARGS,
     "(phases, points flat, lo - first, centre, sums, since_resum, strokes)"},
    {"load", (PyCFunction)Window_load, METH_VARARGS, "the inverse of export"},
    {NULL, NULL, 0, NULL}
};

static PyTypeObject WindowType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "vibscreen._native.StrokeWindowCore",
    .tp_doc = "The stroke window's samples, running sums and strokes "
              "(stroke_window.StrokeWindow's rules in C).",
    .tp_basicsize = sizeof(Window),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Window_init,
    .tp_dealloc = (destructor)Window_dealloc,
    .tp_methods = Window_methods,
};

static int append_row(PyObject *rows, double q0, double q1, double q2, double v0, double v1,
                      double v2, double a0, double a1, double a2)
{
    PyObject *row = Py_BuildValue("(ddddddddd)", q0, q1, q2, v0, v1, v2, a0, a1, a2);
    if (row == NULL)
        return -1;
    int rc = PyList_Append(rows, row);
    Py_DECREF(row);
    return rc;
}

/* linear_substeps(z, r, s, d, hc, F_t, extra, record): integrators'
 * _linear_substeps. r: the 27 acceleration rows of A; s: the 9 of S^-1; d: S^-1 e (3);
 * hc: (h, h^2 (1/2 - beta), h^2 beta, h (1 - gamma), h gamma). */
static PyObject *linear_substeps(PyObject *Py_UNUSED(module), PyObject *const *args,
                                 Py_ssize_t nargs)
{
    if (nargs != 8) {
        PyErr_SetString(PyExc_TypeError,
                        "linear_substeps(z, r, s, d, hc, F_t, extra, record) takes 8 arguments");
        return NULL;
    }
    double z[9], r[27], s[9], d[3], hc[5];
    if (read_doubles(args[0], z, 9, "the state z") < 0
            || read_doubles(args[1], r, 27, "the recurrence's rows r") < 0
            || read_doubles(args[2], s, 9, "the rows s of S^-1") < 0
            || read_doubles(args[3], d, 3, "the exciter's direction d") < 0
            || read_doubles(args[4], hc, 5, "the step's coefficients hc") < 0)
        return NULL;
    int record = PyObject_IsTrue(args[7]);
    if (record < 0)
        return NULL;
    PyObject *F, *ex;
    if (fast_pair(args[5], args[6], "F_t must be a sequence of numbers",
                  "extra must be a sequence of force triples", &F, &ex) < 0)
        return NULL;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(F);
    if (PySequence_Fast_GET_SIZE(ex) < n)       /* zip: the shorter one */
        n = PySequence_Fast_GET_SIZE(ex);
    PyObject *rows = PyList_New(0);
    if (rows == NULL)
        goto fail;
    const double h = hc[0], hh_b = hc[1], hhb = hc[2], h_g = hc[3], hg = hc[4];
    double q0 = z[0], q1 = z[1], q2 = z[2], v0 = z[3], v1 = z[4], v2 = z[5];
    double a0 = z[6], a1 = z[7], a2 = z[8];
    PyObject **Fi = PySequence_Fast_ITEMS(F), **exi = PySequence_Fast_ITEMS(ex);
    for (Py_ssize_t k = 0; k < n; k++) {
        double Fk = PyFloat_AsDouble(Fi[k]), e[3];
        if (Fk == -1.0 && PyErr_Occurred())
            goto fail;
        if (read_doubles(exi[k], e, 3, "an extra force") < 0)
            goto fail;
        double n0 = r[0] * q0 + r[1] * q1 + r[2] * q2 + r[3] * v0 + r[4] * v1 + r[5] * v2
                    + r[6] * a0 + r[7] * a1 + r[8] * a2 + s[0] * e[0] + s[1] * e[1]
                    + s[2] * e[2] + d[0] * Fk;
        double n1 = r[9] * q0 + r[10] * q1 + r[11] * q2 + r[12] * v0 + r[13] * v1
                    + r[14] * v2 + r[15] * a0 + r[16] * a1 + r[17] * a2 + s[3] * e[0]
                    + s[4] * e[1] + s[5] * e[2] + d[1] * Fk;
        double n2 = r[18] * q0 + r[19] * q1 + r[20] * q2 + r[21] * v0 + r[22] * v1
                    + r[23] * v2 + r[24] * a0 + r[25] * a1 + r[26] * a2 + s[6] * e[0]
                    + s[7] * e[1] + s[8] * e[2] + d[2] * Fk;
        q0 = q0 + h * v0 + hh_b * a0 + hhb * n0;
        q1 = q1 + h * v1 + hh_b * a1 + hhb * n1;
        q2 = q2 + h * v2 + hh_b * a2 + hhb * n2;
        v0 = v0 + h_g * a0 + hg * n0;
        v1 = v1 + h_g * a1 + hg * n1;
        v2 = v2 + h_g * a2 + hg * n2;
        a0 = n0;
        a1 = n1;
        a2 = n2;
        if (record && append_row(rows, q0, q1, q2, v0, v1, v2, a0, a1, a2) < 0)
            goto fail;
    }
    if (!record && append_row(rows, q0, q1, q2, v0, v1, v2, a0, a1, a2) < 0)
        goto fail;
    Py_DECREF(F);
    Py_DECREF(ex);
    return rows;
fail:
    Py_XDECREF(rows);
    Py_DECREF(F);
    Py_DECREF(ex);
    return NULL;
}

/* The nonlinear model's internal force and (with tangents) its derivatives:
 * model.ScreenModel.internal_force and internal_force_only, the same expressions in the
 * same order. mo: the 21 support moments of model._MOMENT_NAMES. */
static void internal_force(const double *mo, const double q[3], const double v[3],
                           double f[3], double Kt[9], double Ct[9])
{
    const double Kx = mo[0], Ky = mo[1], Cx = mo[2], Cy = mo[3], A1 = mo[4], A2 = mo[5];
    const double D1 = mo[6], D2 = mo[7], B1 = mo[8], B2 = mo[9], E1 = mo[10], E2 = mo[11];
    const double G1 = mo[12], G2 = mo[13], H1 = mo[14], H2 = mo[15], H3 = mo[16];
    const double H4 = mo[17], P1 = mo[18], P2 = mo[19], P3 = mo[20];
    const double x = q[0], y = q[1], th = q[2], vx = v[0], vy = v[1], w = v[2];
    const double c = cos(th), s = sin(th);
    const double cc = c * c, ss = s * s, cs = c * s;
    const double d2 = cc - ss;
    const double kx_sx = c * A1 - s * A2, kx_sy = s * A1 + c * A2;
    const double ky_sx = c * D1 - s * D2, ky_sy = s * D1 + c * D2;
    const double cx_sx = c * B1 - s * B2, cx_sy = s * B1 + c * B2;
    const double cy_sx = c * E1 - s * E2, cy_sy = s * E1 + c * E2;
    const double c_rot = cc * P1 + ss * P2 + 2.0 * cs * P3;
    const double Fx = -Kx * x - kx_sx + A1 - Cx * vx + w * cx_sy;
    const double Fy = -Ky * y - ky_sy + D2 - Cy * vy - w * cy_sx;
    const double Mz = (-y * ky_sx + x * kx_sy + cs * G1 + d2 * G2 + c * H1 - s * H2
                       - s * H3 - c * H4 - vy * cy_sx + vx * cx_sy - w * c_rot);
    f[0] = -Fx;
    f[1] = -Fy;
    f[2] = -Mz;
    if (Kt == NULL)
        return;
    const double dFx_dth = kx_sy + w * cx_sx;
    const double dFy_dth = -ky_sx + w * cy_sy;
    const double dMz_dth = (y * ky_sy + x * kx_sx + d2 * G1 - 4.0 * cs * G2 - s * H1 - c * H2
                            - c * H3 + s * H4 + vy * cy_sy + vx * cx_sx
                            - w * (2.0 * cs * (P2 - P1) + 2.0 * d2 * P3));
    Kt[0] = Kx; Kt[1] = 0.0; Kt[2] = -dFx_dth;
    Kt[3] = 0.0; Kt[4] = Ky; Kt[5] = -dFy_dth;
    Kt[6] = -kx_sy; Kt[7] = ky_sx; Kt[8] = -dMz_dth;
    Ct[0] = Cx; Ct[1] = 0.0; Ct[2] = -cx_sy;
    Ct[3] = 0.0; Ct[4] = Cy; Ct[5] = cy_sx;
    Ct[6] = -cx_sy; Ct[7] = cy_sx; Ct[8] = c_rot;
}

/* integrators._solve3 (Cramer's rule) */
static void solve3(const double J[9], double b0, double b1, double b2, double x[3])
{
    const double j00 = J[0], j01 = J[1], j02 = J[2], j10 = J[3], j11 = J[4], j12 = J[5];
    const double j20 = J[6], j21 = J[7], j22 = J[8];
    const double c00 = j11 * j22 - j12 * j21;
    const double c01 = j12 * j20 - j10 * j22;
    const double c02 = j10 * j21 - j11 * j20;
    const double det = j00 * c00 + j01 * c01 + j02 * c02;
    x[0] = (b0 * c00 + j01 * (b2 * j12 - b1 * j22) + j02 * (b1 * j21 - b2 * j11)) / det;
    x[1] = (j00 * (b1 * j22 - b2 * j12) + b0 * c01 + j02 * (b2 * j10 - b1 * j20)) / det;
    x[2] = (j00 * (b2 * j11 - b1 * j21) + j01 * (b1 * j20 - b2 * j10) + b0 * c02) / det;
}

#define NEWTON_CONSTANTS 32

/* newton_substeps(z, h, F_t, extra, record, constants) -> (rows, iterations, status, k,
 * residual): integrators.Integrator._newton_substeps. constants: alpha_m, alpha_f, gamma,
 * beta, the mass diagonal (3), tol (N), max_iter, the force angle, the exciter's moment
 * arm, the 21 support moments (NEWTON_CONSTANTS numbers). status 0: done; 1: a non-finite
 * residual at substep k; 2: substep k did not converge (residual: its last). The caller
 * raises; rows then hold the substeps before k. */
static PyObject *newton_substeps(PyObject *Py_UNUSED(module), PyObject *const *args,
                                 Py_ssize_t nargs)
{
    if (nargs != 6) {
        PyErr_SetString(PyExc_TypeError,
                        "newton_substeps(z, h, F_t, extra, record, constants) takes 6 arguments");
        return NULL;
    }
    double z[9], k_[NEWTON_CONSTANTS];
    if (read_doubles(args[0], z, 9, "the state z") < 0
            || read_doubles(args[5], k_, NEWTON_CONSTANTS, "the Newton constants") < 0)
        return NULL;
    const double h = PyFloat_AsDouble(args[1]);
    if (h == -1.0 && PyErr_Occurred())
        return NULL;
    int record = PyObject_IsTrue(args[4]);
    if (record < 0)
        return NULL;
    const double am = k_[0], af = k_[1], g = k_[2], b = k_[3];
    const double m0 = k_[4], m1 = k_[5], m2 = k_[6], tol = k_[7];
    const long max_iter = (long)k_[8];
    const double force_angle = k_[9], arm = k_[10];
    const double *mo = k_ + 11;
    PyObject *F, *ex;
    if (fast_pair(args[2], args[3], "F_t must be a sequence of numbers",
                  "extra must be a sequence of force triples", &F, &ex) < 0)
        return NULL;
    PyObject *rows = PyList_New(0);
    if (rows == NULL)
        goto fail;
    const double hb = h * h * b, hg = h * g;
    const double cm = 1.0 - am, cf = 1.0 - af;
    const double hh_b = h * h * (0.5 - b);
    const double h_g = h * (1.0 - g);
    double q[3] = {z[0], z[1], z[2]}, v[3] = {z[3], z[4], z[5]}, a[3] = {z[6], z[7], z[8]};
    double f0[3], f1[3], Kt[9], Ct[9];
    internal_force(mo, q, v, f0, NULL, NULL);
    Py_ssize_t n = PySequence_Fast_GET_SIZE(F);
    long iterations = 0;
    int status = 0;
    Py_ssize_t failed_k = -1;
    double res = 0.0;
    PyObject **Fi = PySequence_Fast_ITEMS(F);
    for (Py_ssize_t k = 0; k < n; k++) {
        const double Fk = PyFloat_AsDouble(Fi[k]);
        if (Fk == -1.0 && PyErr_Occurred())
            goto fail;
        double e[3];
        if (k >= PySequence_Fast_GET_SIZE(ex)) {
            PyErr_SetString(PyExc_ValueError, "extra has fewer force triples than F_t");
            goto fail;
        }
        if (read_doubles(PySequence_Fast_GET_ITEM(ex, k), e, 3, "an extra force") < 0)
            goto fail;
        const double qp0 = q[0] + h * v[0] + hh_b * a[0];
        const double qp1 = q[1] + h * v[1] + hh_b * a[1];
        const double qp2 = q[2] + h * v[2] + hh_b * a[2];
        const double vp0 = v[0] + h_g * a[0];
        const double vp1 = v[1] + h_g * a[1];
        const double vp2 = v[2] + h_g * a[2];
        const double c0 = am * m0 * a[0] + af * f0[0] - e[0];
        const double c1 = am * m1 * a[1] + af * f0[1] - e[1];
        const double c2 = am * m2 * a[2] + af * f0[2] - e[2];
        double a10 = a[0], a11 = a[1], a12 = a[2];
        double q1[3], v1[3];
        int tangent = 1, converged = 0;
        long it;
        for (it = 1; it <= max_iter; it++) {
            q1[0] = qp0 + hb * a10; q1[1] = qp1 + hb * a11; q1[2] = qp2 + hb * a12;
            v1[0] = vp0 + hg * a10; v1[1] = vp1 + hg * a11; v1[2] = vp2 + hg * a12;
            if (tangent)
                internal_force(mo, q1, v1, f1, Kt, Ct);
            else
                internal_force(mo, q1, v1, f1, NULL, NULL);
            const double th_m = cf * q1[2] + af * q[2];
            const double ang = force_angle + th_m;
            const double ca = cos(ang), sa = sin(ang);
            const double e0 = Fk * ca, e1 = Fk * sa, e2 = Fk * arm, dex = -Fk * sa, dey = Fk * ca;
            const double r0 = cm * m0 * a10 + cf * f1[0] - e0 + c0;
            const double r1 = cm * m1 * a11 + cf * f1[1] - e1 + c1;
            const double r2 = cm * m2 * a12 + cf * f1[2] - e2 + c2;
            if (-tol <= r0 && r0 <= tol && -tol <= r1 && r1 <= tol && -tol <= r2 && r2 <= tol) {
                converged = 1;
                break;
            }
            /* Python's max(abs(r0), abs(r1), abs(r2)): the first of equals, NaN kept only
             * where it comes first */
            res = fabs(r0);
            if (fabs(r1) > res)
                res = fabs(r1);
            if (fabs(r2) > res)
                res = fabs(r2);
            if (!isfinite(res)) {
                status = 1;
                failed_k = k;
                goto done;
            }
            if (!tangent)
                internal_force(mo, q1, v1, f1, Kt, Ct);
            double J[9], d[3];
            J[0] = cm * m0 + cf * (hb * Kt[0] + hg * Ct[0]);
            J[1] = cf * (hb * Kt[1] + hg * Ct[1]);
            J[2] = cf * (hb * (Kt[2] - dex) + hg * Ct[2]);
            J[3] = cf * (hb * Kt[3] + hg * Ct[3]);
            J[4] = cm * m1 + cf * (hb * Kt[4] + hg * Ct[4]);
            J[5] = cf * (hb * (Kt[5] - dey) + hg * Ct[5]);
            J[6] = cf * (hb * Kt[6] + hg * Ct[6]);
            J[7] = cf * (hb * Kt[7] + hg * Ct[7]);
            J[8] = cm * m2 + cf * (hb * Kt[8] + hg * Ct[8]);
            solve3(J, -r0, -r1, -r2, d);
            a10 += d[0];
            a11 += d[1];
            a12 += d[2];
            tangent = 0;
        }
        if (!converged) {
            status = 2;
            failed_k = k;
            goto done;
        }
        iterations += it;
        memcpy(q, q1, sizeof q);
        memcpy(v, v1, sizeof v);
        a[0] = a10; a[1] = a11; a[2] = a12;
        memcpy(f0, f1, sizeof f0);
        if (record && append_row(rows, q[0], q[1], q[2], v[0], v[1], v[2], a[0], a[1], a[2]) < 0)
            goto fail;
    }
    if (!record && append_row(rows, q[0], q[1], q[2], v[0], v[1], v[2], a[0], a[1], a[2]) < 0)
        goto fail;
done:
    Py_DECREF(F);
    Py_DECREF(ex);
    {
        PyObject *out = Py_BuildValue("(Nlind)", rows, iterations, status, failed_k, res);
        return out;
    }
fail:
    Py_XDECREF(rows);
    Py_DECREF(F);
    Py_DECREF(ex);
    return NULL;
}

static PyMethodDef module_methods[] = {
    {"linear_substeps", (PyCFunction)(void (*)(void))linear_substeps, METH_FASTCALL,
     "linear_substeps(z, r, s, d, hc, F_t, extra, record) -> rows (9-tuples): the linear "
     "Newmark substeps of integrators.Integrator._linear_substeps"},
    {"newton_substeps", (PyCFunction)(void (*)(void))newton_substeps, METH_FASTCALL,
     "newton_substeps(z, h, F_t, extra, record, constants) -> (rows, iterations, status, k, "
     "residual): the nonlinear substeps of integrators.Integrator._newton_substeps"},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT, "_native",
    "The one-step path's arithmetic in C (stroke window, linear and Newton substeps).", -1,
    module_methods, NULL, NULL, NULL, NULL
};

PyMODINIT_FUNC PyInit__native(void)
{
    if (PyType_Ready(&WindowType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module_def);
    if (m == NULL)
        return NULL;
    Py_INCREF(&WindowType);
    if (PyModule_AddObject(m, "StrokeWindowCore", (PyObject *)&WindowType) < 0) {
        Py_DECREF(&WindowType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
