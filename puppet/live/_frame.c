/* The steady mapping frame, compiled: what the scalar path's generated ``stable`` and ``fstable`` compute
 * (puppet/live/evaluator.py, _scalar_source), operation for operation over C doubles, so that a take is the
 * same bit for bit whichever of the two runs it. Built with floating-point contraction off (no fused
 * multiply-add), the only way the same operations could round differently.
 *
 * A Frame is made for one mapping at one frame period from a table of channels and components (see
 * evaluator._NativeSpec) and the state it shares with the Python side: the list of raw values the events land
 * in, the route table (control name -> raw slot), the frame counter and the float32 buffer. It handles what
 * the scalar path handles once steady (buttons with their attack and release, x/y circles included), priority
 * combining left out (those mappings keep the generated Python).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>
#include <math.h>
#include <string.h>

enum {
    F_LO = 1, F_SCALE = 2, F_INVERT = 4, F_DEADZONE = 8, F_BIPOLAR = 16, F_SMOOTH = 32, F_SPEED = 64,
    F_BUTTON = 128, F_TOGGLE = 256,
};
enum { C_LINEAR = 0, C_EXPO2 = 1, C_EXPO = 2, C_S2 = 3, C_S = 4, C_POINTS = 5 };

typedef struct {
    int flags, curve, filt; /* filt: the index of its filter state, -1 for none */
    double lo, scale, dz, dzgain, ex, olo, span, mid, half, c1tb, c2, tn;
    Py_ssize_t p0, np; /* its points, in the shared table */
    Py_ssize_t li;     /* a button's level, in the levels; -1 for none */
    double up, dn;     /* a button's level change a frame going up and down */
} Chan;

typedef struct {
    Py_ssize_t j, t0, nt; /* the component, its terms in the shared table */
} Comp;

typedef struct {
    PyObject_HEAD
    Py_ssize_t n, k, nm, nf;
    int mode_max, bounded;
    Chan *ch;
    Comp *cm;
    Py_ssize_t *tc;  /* term channel */
    double *tw;      /* term weight (1.0: the value as it is) */
    double *px, *py; /* points tables */
    double *x, *d;   /* filter state: value, speed (times its factor) */
    double *r, *o, *s, *y, *mx, *mn;
    Py_ssize_t ng, nl;
    Py_ssize_t *ga, *gb; /* the channels in groups: one, or the two of an x/y circle (gb -1 for none) */
    int *gc;             /* whether the group limits its pair to the unit circle */
    double *lv;          /* the buttons' levels */
    PyObject *pressed, *latched;
    Py_ssize_t *slot; /* events taken, before they are written */
    PyObject **val;
    Py_ssize_t cap;
    int boxed;
    double rm, rr;
    PyObject *raw, *routes, *counter, *copy, *on_limits, *slow, *lim, *kind;
    PyTypeObject *tried;  /* the last event class looked at (once per class, not per frame) */
    PyTypeObject *evtype; /* the event class whose slots are read directly, and where: */
    Py_ssize_t off_kind, off_control, off_value;
    float *out;
    Py_buffer view;
    int have_view, ready;
} Frame;

/* the Python objects a Frame holds: the collector must see them, since its callbacks (bound methods of the
 * Python frame that holds it) close a cycle */
static int Frame_traverse(Frame *f, visitproc visit, void *arg) {
    Py_VISIT(f->raw); Py_VISIT(f->routes); Py_VISIT(f->counter); Py_VISIT(f->copy); Py_VISIT(f->on_limits);
    Py_VISIT(f->slow); Py_VISIT(f->lim); Py_VISIT(f->kind); Py_VISIT(f->evtype); Py_VISIT(f->tried);
    Py_VISIT(f->pressed);
    Py_VISIT(f->latched);
    if (f->have_view) Py_VISIT(f->view.obj);
    return 0;
}

static int Frame_clear(Frame *f) {
    f->ready = 0;
    Py_CLEAR(f->raw); Py_CLEAR(f->routes); Py_CLEAR(f->counter); Py_CLEAR(f->copy); Py_CLEAR(f->on_limits);
    Py_CLEAR(f->slow); Py_CLEAR(f->lim); Py_CLEAR(f->kind); Py_CLEAR(f->evtype); Py_CLEAR(f->tried);
    Py_CLEAR(f->pressed);
    Py_CLEAR(f->latched);
    if (f->have_view) {
        f->have_view = 0;
        PyBuffer_Release(&f->view);
    }
    return 0;
}

static void Frame_dealloc(Frame *f) {
    PyObject_GC_UnTrack(f);
    Frame_clear(f);
    PyMem_Free(f->ch); PyMem_Free(f->cm); PyMem_Free(f->tc); PyMem_Free(f->tw); PyMem_Free(f->px);
    PyMem_Free(f->py); PyMem_Free(f->x); PyMem_Free(f->d); PyMem_Free(f->r); PyMem_Free(f->o); PyMem_Free(f->y);
    PyMem_Free(f->mx); PyMem_Free(f->mn); PyMem_Free(f->slot); PyMem_Free(f->val);
    PyMem_Free(f->s); PyMem_Free(f->ga); PyMem_Free(f->gb); PyMem_Free(f->gc); PyMem_Free(f->lv);
    Py_TYPE(f)->tp_free((PyObject *)f);
}

static double item_f(PyObject *seq, Py_ssize_t i) {
    PyObject *v = PySequence_GetItem(seq, i);
    if (!v) return -1.0;
    double x = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return x;
}

static Py_ssize_t item_n(PyObject *seq, Py_ssize_t i) {
    PyObject *v = PySequence_GetItem(seq, i);
    if (!v) return -1;
    Py_ssize_t x = PyLong_AsSsize_t(v);
    Py_DECREF(v);
    return x;
}

#define ALLOC(p, type, count)                                          \
    do {                                                               \
        (p) = (type *)PyMem_Calloc((size_t)((count) > 0 ? (count) : 1), sizeof(type)); \
        if (!(p)) { PyErr_NoMemory(); return -1; }                     \
    } while (0)

/* Frame(chans, comps, points, groups, mode_max, bounded, raw, routes, counter, pressed, latched, b32, X, D, L,
 *       on_limits, slow)
 *   chans: per channel (flags, curve, filt, lo, scale, dz, dzgain, ex, olo, span, mid, half, c1tb, c2, tn,
 *          p0, np, li, up, dn); comps: per moved component (j, ((channel, weight), ...)); points: (xs, ys) flat
 *          lists; groups: (a, b or -1, circle) in the order the channels are worked out. */
static int Frame_init(Frame *f, PyObject *args, PyObject *kw) {
    PyObject *chans, *comps, *points, *groups, *raw, *routes, *counter, *pressed, *latched, *b32, *X, *D, *L;
    PyObject *on_limits, *slow;
    int mode_max, bounded;
    if (!PyArg_ParseTuple(args, "OOOOppO!OO!O!O!OOOOOO", &chans, &comps, &points, &groups, &mode_max, &bounded,
                          &PyList_Type, &raw, &routes, &PyList_Type, &counter, &PyList_Type, &pressed,
                          &PyList_Type, &latched, &b32, &X, &D, &L, &on_limits, &slow))
        return -1;
    if (f->ch) {
        PyErr_SetString(PyExc_RuntimeError, "a Frame is made once");
        return -1;
    }
    Py_ssize_t n = PySequence_Size(chans), nm = PySequence_Size(comps), nf = PySequence_Size(X);
    Py_ssize_t ng = PySequence_Size(groups), nl = PySequence_Size(L);
    if (n < 0 || nm < 0 || nf < 0 || ng < 0 || nl < 0) return -1;
    if (PyList_GET_SIZE(pressed) < n || PyList_GET_SIZE(latched) < n) {
        PyErr_SetString(PyExc_ValueError, "the button lists must hold one entry a channel");
        return -1;
    }
    if (PyList_GET_SIZE(raw) != n + 1) {
        PyErr_SetString(PyExc_ValueError, "the raw list must hold one value a channel and the spare slot");
        return -1;
    }
    f->n = n; f->nm = nm; f->nf = nf; f->mode_max = mode_max; f->bounded = bounded;
    ALLOC(f->ch, Chan, n); ALLOC(f->cm, Comp, nm); ALLOC(f->x, double, nf); ALLOC(f->d, double, nf);
    ALLOC(f->r, double, n + 1); ALLOC(f->o, double, n); ALLOC(f->s, double, n);
    ALLOC(f->ga, Py_ssize_t, ng); ALLOC(f->gb, Py_ssize_t, ng); ALLOC(f->gc, int, ng); ALLOC(f->lv, double, nl);
    f->ng = ng; f->nl = nl;
    for (Py_ssize_t g = 0; g < ng; g++) {
        PyObject *t = PySequence_GetItem(groups, g);
        if (!t) return -1;
        f->ga[g] = item_n(t, 0); f->gb[g] = item_n(t, 1); f->gc[g] = (int)item_n(t, 2);
        Py_DECREF(t);
        if (PyErr_Occurred()) return -1;
        if (f->ga[g] < 0 || f->ga[g] >= n || f->gb[g] < -1 || f->gb[g] >= n || (f->gc[g] && f->gb[g] < 0)) {
            PyErr_SetString(PyExc_ValueError, "bad group");
            return -1;
        }
    }
    for (Py_ssize_t i = 0; i < nl; i++) f->lv[i] = item_f(L, i);
    if (PyErr_Occurred()) return -1;
    for (Py_ssize_t c = 0; c < n; c++) {
        PyObject *t = PySequence_GetItem(chans, c);
        if (!t) return -1;
        Chan *h = &f->ch[c];
        h->flags = (int)item_n(t, 0); h->curve = (int)item_n(t, 1); h->filt = (int)item_n(t, 2);
        double *dst[] = {&h->lo, &h->scale, &h->dz, &h->dzgain, &h->ex, &h->olo, &h->span, &h->mid, &h->half,
                         &h->c1tb, &h->c2, &h->tn};
        for (int i = 0; i < 12; i++) *dst[i] = item_f(t, 3 + i);
        h->p0 = item_n(t, 15); h->np = item_n(t, 16);
        h->li = item_n(t, 17); h->up = item_f(t, 18); h->dn = item_f(t, 19);
        Py_DECREF(t);
        if (PyErr_Occurred()) return -1;
        if (h->filt >= nf || ((h->flags & F_SMOOTH) && h->filt < 0) || h->li >= nl ||
            (h->curve == C_POINTS && (h->np < 1 || h->p0 < 0)) || ((h->flags & F_BUTTON) && h->li < 0)) {
            PyErr_SetString(PyExc_ValueError, "bad channel table");
            return -1;
        }
    }
    Py_ssize_t nt = 0;
    for (Py_ssize_t m = 0; m < nm; m++) {
        PyObject *t = PySequence_GetItem(comps, m);
        if (!t) return -1;
        PyObject *terms = PySequence_GetItem(t, 1);
        if (!terms) { Py_DECREF(t); return -1; }
        f->cm[m].j = item_n(t, 0);
        f->cm[m].t0 = nt;
        f->cm[m].nt = PySequence_Size(terms);
        nt += f->cm[m].nt;
        Py_DECREF(terms); Py_DECREF(t);
        if (PyErr_Occurred()) return -1;
    }
    ALLOC(f->tc, Py_ssize_t, nt); ALLOC(f->tw, double, nt);
    ALLOC(f->y, double, nm); ALLOC(f->mx, double, nm); ALLOC(f->mn, double, nm);
    for (Py_ssize_t m = 0; m < nm; m++) {
        PyObject *t = PySequence_GetItem(comps, m);
        PyObject *terms = t ? PySequence_GetItem(t, 1) : NULL;
        Py_XDECREF(t);
        if (!terms) return -1;
        for (Py_ssize_t i = 0; i < f->cm[m].nt; i++) {
            PyObject *cw = PySequence_GetItem(terms, i);
            if (!cw) { Py_DECREF(terms); return -1; }
            f->tc[f->cm[m].t0 + i] = item_n(cw, 0);
            f->tw[f->cm[m].t0 + i] = item_f(cw, 1);
            Py_DECREF(cw);
        }
        Py_DECREF(terms);
        if (PyErr_Occurred()) return -1;
        if (f->cm[m].nt < 1) { PyErr_SetString(PyExc_ValueError, "a moved component has no term"); return -1; }
    }
    for (Py_ssize_t i = 0; i < nt; i++)
        if (f->tc[i] < 0 || f->tc[i] >= n) { PyErr_SetString(PyExc_ValueError, "bad term"); return -1; }
    PyObject *xs = PySequence_GetItem(points, 0), *ys = xs ? PySequence_GetItem(points, 1) : NULL;
    if (!ys) { Py_XDECREF(xs); return -1; }
    Py_ssize_t npts = PySequence_Size(xs);
    if (npts < 0 || PySequence_Size(ys) != npts) {
        Py_DECREF(xs); Py_DECREF(ys);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "bad points table");
        return -1;
    }
    f->px = (double *)PyMem_Calloc((size_t)(npts ? npts : 1), sizeof(double));
    f->py = (double *)PyMem_Calloc((size_t)(npts ? npts : 1), sizeof(double));
    if (!f->px || !f->py) { Py_DECREF(xs); Py_DECREF(ys); PyErr_NoMemory(); return -1; }
    for (Py_ssize_t i = 0; i < npts; i++) { f->px[i] = item_f(xs, i); f->py[i] = item_f(ys, i); }
    Py_DECREF(xs); Py_DECREF(ys);
    if (PyErr_Occurred()) return -1;
    for (Py_ssize_t c = 0; c < n; c++)
        if (f->ch[c].curve == C_POINTS && f->ch[c].p0 + f->ch[c].np > npts) {
            PyErr_SetString(PyExc_ValueError, "bad points range");
            return -1;
        }
    for (Py_ssize_t i = 0; i < nf; i++) { f->x[i] = item_f(X, i); f->d[i] = item_f(D, i); }
    if (PyErr_Occurred()) return -1;
    if (PyObject_GetBuffer(b32, &f->view, PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS) < 0) return -1;
    f->have_view = 1;
    if (f->view.itemsize != 4 || !f->view.format || strcmp(f->view.format, "f") != 0) {
        PyErr_SetString(PyExc_ValueError, "the output buffer must be float32");
        return -1;
    }
    f->k = f->view.len / 4;
    for (Py_ssize_t m = 0; m < nm; m++)
        if (f->cm[m].j < 0 || f->cm[m].j >= f->k) { PyErr_SetString(PyExc_ValueError, "bad component"); return -1; }
    f->out = (float *)f->view.buf;
    f->copy = PyObject_GetAttrString(b32, "copy");
    if (!f->copy) return -1;
    f->kind = PyUnicode_InternFromString("continuous");
    if (!f->kind) return -1;
    Py_INCREF(raw); f->raw = raw;
    Py_INCREF(routes); f->routes = routes;
    Py_INCREF(counter); f->counter = counter;
    Py_INCREF(pressed); f->pressed = pressed;
    Py_INCREF(latched); f->latched = latched;
    Py_INCREF(on_limits); f->on_limits = on_limits;
    Py_INCREF(slow); f->slow = slow;
    f->ready = 1;
    return 0;
}

static int unready(Frame *f) {
    if (f->ready) return 0;
    PyErr_SetString(PyExc_RuntimeError, "this Frame was not made (or was cleared)");
    return -1;
}

/* np.interp for one value, as evaluator._interp */
static double interp(double x, const double *xs, const double *ys, Py_ssize_t m) {
    if (x >= xs[m - 1]) return ys[m - 1];
    if (x < xs[0]) return ys[0];
    Py_ssize_t j = 0;
    while (xs[j + 1] <= x) j++;
    if (xs[j] == x) return ys[j];
    return (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]) * (x - xs[j]) + ys[j];
}

/* a channel's input range to its shaped output f->o[c] (and its signed position f->s[c], for a circle) */
static void shape(Frame *f, Py_ssize_t c) {
    const Chan *h = &f->ch[c];
    if (h->flags & F_BUTTON) return;
    double u = f->r[c], s = 0.0, sg = 0.0;
    if (h->flags & F_LO) u = u - h->lo;
    if (h->flags & F_SCALE) u = u * h->scale;
    if (u < 0.0) u = 0.0;
    else if (u > 1.0) u = 1.0;
    if (h->flags & F_BIPOLAR) {
        s = (h->flags & F_INVERT) ? -(2.0 * u - 1.0) : 2.0 * u - 1.0;
        sg = s > 0.0 ? 1.0 : (s < 0.0 ? -1.0 : 0.0);
        u = fabs(s);
    } else if (h->flags & F_INVERT) {
        u = 1.0 - u;
    }
    if (h->flags & F_DEADZONE) {
        u = u - h->dz;
        if (u < 0.0) u = 0.0;
        u = u * h->dzgain;
    }
    switch (h->curve) {
    case C_EXPO2: u = u * u; break;
    case C_EXPO: u = pow(u, h->ex); break;
    case C_S2: {
        double q = 1.0 - u, p = u * u;
        u = p / (p + q * q);
        break;
    }
    case C_S: {
        double p = pow(u, h->ex);
        double q = p + pow(1.0 - u, h->ex);
        u = p / (q > 1e-300 ? q : 1e-300);
        break;
    }
    case C_POINTS: u = interp(u, f->px + h->p0, f->py + h->p0, h->np); break;
    default: break;
    }
    if (h->flags & F_BIPOLAR) {
        f->s[c] = sg * u;
        f->o[c] = h->mid + f->s[c] * h->half;
    } else {
        f->s[c] = u;
        f->o[c] = h->olo + u * h->span;
    }
}

static int truth(PyObject *list, Py_ssize_t c) {
    PyObject *v = PyList_GET_ITEM(list, c);
    if (v == Py_True) return 1;
    if (v == Py_False) return 0;
    int t = PyObject_IsTrue(v);
    if (t < 0) { PyErr_Clear(); return 0; }
    return t;
}

/* a button's envelope, then a channel's One Euro filter, on f->o[c] */
static void late(Frame *f, Py_ssize_t c) {
    const Chan *h = &f->ch[c];
    double o = f->o[c];
    if (h->flags & F_BUTTON) {
        double l = f->lv[h->li];
        if (truth((h->flags & F_TOGGLE) ? f->latched : f->pressed, c)) {
            l = l + h->up;
            if (l > 1.0) l = 1.0;
        } else {
            l = l - h->dn;
            if (l < 0.0) l = 0.0;
        }
        f->lv[h->li] = l;
        o = h->olo + l * h->span;
    }
    if (h->flags & F_SMOOTH) {
        const int i = h->filt;
        double st = o - f->x[i];
        if (h->flags & F_SPEED) {
            double dd = h->c1tb * st + h->c2 * f->d[i];
            f->d[i] = dd;
            o = o - st / (h->tn + (dd >= 0.0 ? dd : -dd));
        } else {
            o = o - st / h->tn;
        }
        f->x[i] = o;
    }
    f->o[c] = o;
}

/* the channels and components of one steady frame, from the raw values in f->r, into f->y */
static void compute(Frame *f) {
    for (Py_ssize_t g = 0; g < f->ng; g++) {
        const Py_ssize_t a = f->ga[g], b = f->gb[g];
        shape(f, a);
        if (b >= 0) shape(f, b);
        if (f->gc[g]) { /* an x/y entry limited to the unit circle */
            const Chan *h = &f->ch[a];
            double rr = sqrt(f->s[a] * f->s[a] + f->s[b] * f->s[b]);
            if (rr > 1.0) {
                double sc = 1.0 / rr;
                f->o[a] = h->mid + f->s[a] * sc * h->half;
                f->o[b] = h->mid + f->s[b] * sc * h->half;
            }
        }
        late(f, a);
        if (b >= 0) late(f, b);
    }
    for (Py_ssize_t m = 0; m < f->nm; m++) {
        const Comp *cm = &f->cm[m];
        const Py_ssize_t *tc = f->tc + cm->t0;
        const double *tw = f->tw + cm->t0;
        double v = tw[0] == 1.0 ? f->o[tc[0]] : f->o[tc[0]] * tw[0];
        for (Py_ssize_t i = 1; i < cm->nt; i++) {
            double t = tw[i] == 1.0 ? f->o[tc[i]] : f->o[tc[i]] * tw[i];
            if (f->mode_max) {
                if (fabs(t) > fabs(v)) v = t;
            } else {
                v = v + t;
            }
        }
        f->y[m] = v;
    }
}

static PyObject *listing(Frame *f) {
    PyObject *out = PyList_New(f->k);
    if (!out) return NULL;
    for (Py_ssize_t j = 0; j < f->k; j++) {
        PyObject *z = PyFloat_FromDouble(0.0);
        if (!z) { Py_DECREF(out); return NULL; }
        PyList_SET_ITEM(out, j, z);
    }
    for (Py_ssize_t m = 0; m < f->nm; m++) {
        PyObject *v = PyFloat_FromDouble(f->y[m]);
        if (!v) { Py_DECREF(out); return NULL; }
        PyList_SetItem(out, f->cm[m].j, v);
    }
    return out;
}

static int read_limits(Frame *f, PyObject *lim) {
    /* on_limits(LIM) -> (boxed, max_norm, values) */
    PyObject *got = PyObject_CallOneArg(f->on_limits, lim);
    if (!got) return -1;
    PyObject *vals = NULL;
    int boxed = 0;
    double rm = 0.0;
    if (!PyArg_ParseTuple(got, "pdO", &boxed, &rm, &vals)) { Py_DECREF(got); return -1; }
    for (Py_ssize_t m = 0; m < f->nm; m++) {
        double v = item_f(vals, f->cm[m].j);
        f->mx[m] = v;
        f->mn[m] = -v;
    }
    Py_DECREF(got);
    if (PyErr_Occurred()) return -1;
    f->boxed = boxed; f->rm = rm; f->rr = rm * rm;
    Py_INCREF(lim);
    Py_XSETREF(f->lim, lim);
    return 0;
}

static int bump(Frame *f) {
    if (PyList_GET_SIZE(f->counter) < 1) {
        PyErr_SetString(PyExc_RuntimeError, "the frame counter is empty");
        return -1;
    }
    long c = PyLong_AsLong(PyList_GET_ITEM(f->counter, 0));
    if (c == -1 && PyErr_Occurred()) return -1;
    PyObject *c1 = PyLong_FromLong(c + 1);
    if (!c1) return -1;
    PyList_SetItem(f->counter, 0, c1);
    return 0;
}

static int read_raw(Frame *f) {
    PyObject *raw = f->raw;
    if (PyList_GET_SIZE(raw) != f->n + 1 || PyList_GET_SIZE(f->pressed) < f->n ||
        PyList_GET_SIZE(f->latched) < f->n) {
        PyErr_SetString(PyExc_RuntimeError, "the state lists changed size");
        return -1;
    }
    for (Py_ssize_t i = 0; i <= f->n; i++) {
        PyObject *v = PyList_GET_ITEM(raw, i);
        double x = PyFloat_CheckExact(v) ? PyFloat_AS_DOUBLE(v) : PyFloat_AsDouble(v);
        if (x == -1.0 && PyErr_Occurred()) return -1;
        f->r[i] = x;
    }
    return 0;
}

/* the rest of the frame once the raw values are read: compute, then (with limits) clamp into float32 */
static PyObject *finish(Frame *f, PyObject *lim) {
    compute(f);
    if (!f->bounded) {
        double g = 0.0;
        for (Py_ssize_t m = 0; m < f->nm; m++) g = m ? g + f->y[m] : f->y[m];
        if (f->nm && g - g != 0.0) {
            PyObject *vals = listing(f);
            if (!vals) return NULL;
            PyObject *res = PyObject_CallFunctionObjArgs(f->slow, vals, lim, NULL);
            Py_DECREF(vals);
            return res;
        }
    }
    if (lim == Py_None) return listing(f);
    if (lim != f->lim && read_limits(f, lim) < 0) return NULL;
    double *y = f->y;
    const Py_ssize_t nm = f->nm;
    if (f->boxed) {
        for (Py_ssize_t m = 0; m < nm; m++) {
            if (y[m] < f->mn[m]) y[m] = f->mn[m];
            if (y[m] > f->mx[m]) y[m] = f->mx[m];
        }
    }
    double n2 = 0.0;
    for (Py_ssize_t m = 0; m < nm; m++) n2 = m ? n2 + y[m] * y[m] : y[m] * y[m];
    float *out = f->out;
    if (n2 > f->rr) {
        double s = f->rm / sqrt(n2);
        for (Py_ssize_t m = 0; m < nm; m++) out[f->cm[m].j] = (float)(y[m] * s);
    } else {
        for (Py_ssize_t m = 0; m < nm; m++) out[f->cm[m].j] = (float)y[m];
    }
    return PyObject_CallNoArgs(f->copy);
}

/* stable(LIM): the steady frame on the raw values as they are */
static PyObject *Frame_stable(Frame *f, PyObject *lim) {
    if (unready(f) < 0 || bump(f) < 0 || read_raw(f) < 0) return NULL;
    return finish(f, lim);
}

/* where an object slot of ``tp`` named ``name`` lies (a class with __slots__, as ControlEvent), or -1 */
static Py_ssize_t slot_offset(PyTypeObject *tp, const char *name) {
    PyObject *d = PyDict_GetItemString(tp->tp_dict, name); /* borrowed; the class's own, not a base's */
    if (!d || Py_TYPE(d) != &PyMemberDescr_Type) return -1;
    PyMemberDef *m = ((PyMemberDescrObject *)d)->d_member;
    if (m->type != T_OBJECT_EX || (m->flags & READ_RESTRICTED)) return -1;
    return m->offset;
}

/* the events' class: read its slots directly when it has them all and no __getattribute__ of its own (each
 * class is looked at once) */
static void learn_type(Frame *f, PyTypeObject *tp) {
    if (f->evtype == tp || f->tried == tp) return;
    Py_INCREF(tp);
    Py_XSETREF(f->tried, tp);
    if (f->evtype) return; /* the class learnt first keeps its direct reads; another is read by getattr */
    if (tp->tp_getattro != PyObject_GenericGetAttr) return;
    Py_ssize_t k = slot_offset(tp, "kind"), c = slot_offset(tp, "control"), v = slot_offset(tp, "value");
    if (k < 0 || c < 0 || v < 0) return;
    Py_INCREF(tp);
    f->evtype = tp;
    f->off_kind = k; f->off_control = c; f->off_value = v;
}

static inline PyObject *slot_get(PyObject *ev, Py_ssize_t off) {
    PyObject *v = *(PyObject **)((char *)ev + off);
    Py_XINCREF(v);
    return v;
}

/* fstable(EV, LIM): take the frame's events first (every one continuous, to a known control, with a finite
 * value; else None, nothing changed: the general way), then the steady frame */
static PyObject *Frame_fstable(Frame *f, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "fstable(events, limits)");
        return NULL;
    }
    if (unready(f) < 0) return NULL;
    PyObject *seq = PySequence_Fast(args[0], "the events must be a sequence");
    if (!seq) return NULL;
    Py_ssize_t ne = PySequence_Fast_GET_SIZE(seq);
    PyObject **items = PySequence_Fast_ITEMS(seq);
    if (ne && Py_TYPE(items[0]) != f->evtype) learn_type(f, Py_TYPE(items[0]));
    if (PyList_Check(seq)) { /* events whose attributes run Python code get a tuple: a list could change */
        for (Py_ssize_t i = 0; i < ne; i++) {
            if (Py_TYPE(items[i]) != f->evtype) {
                PyObject *t = PyList_AsTuple(seq);
                Py_DECREF(seq);
                if (!t) return NULL;
                seq = t;
                items = PySequence_Fast_ITEMS(seq);
                break;
            }
        }
    }
    if (ne > f->cap) {
        Py_ssize_t cap = ne * 2;
        Py_ssize_t *slot = (Py_ssize_t *)PyMem_Realloc(f->slot, (size_t)cap * sizeof(Py_ssize_t));
        if (slot) f->slot = slot;
        PyObject **val = (PyObject **)PyMem_Realloc(f->val, (size_t)cap * sizeof(PyObject *));
        if (val) f->val = val;
        if (!slot || !val) { Py_DECREF(seq); return PyErr_NoMemory(); }
        f->cap = cap;
    }
    static PyObject *s_kind, *s_control, *s_value;
    if (!s_kind) {
        s_kind = PyUnicode_InternFromString("kind");
        s_control = PyUnicode_InternFromString("control");
        s_value = PyUnicode_InternFromString("value");
        if (!s_kind || !s_control || !s_value) { Py_DECREF(seq); return NULL; }
    }
    Py_ssize_t taken = 0;
    int ok = 1;
    for (Py_ssize_t i = 0; i < ne && ok; i++) {
        PyObject *ev = items[i];
        const int direct = Py_TYPE(ev) == f->evtype;
        PyObject *kind = direct ? slot_get(ev, f->off_kind) : PyObject_GetAttr(ev, s_kind);
        if (!kind) {
            if (direct) { ok = 0; break; } /* an unset slot: the general way says so */
            ok = -1;
            break;
        }
        int same = kind == f->kind;
        if (!same) {
            same = PyUnicode_Check(kind) ? PyUnicode_Compare(kind, f->kind) == 0 : 0;
            if (PyErr_Occurred()) PyErr_Clear();
        }
        Py_DECREF(kind);
        if (!same) { ok = 0; break; }
        PyObject *control = direct ? slot_get(ev, f->off_control) : PyObject_GetAttr(ev, s_control);
        if (!control) { ok = direct ? 0 : -1; break; }
        PyObject *slot = PyDict_GetItemWithError(f->routes, control); /* borrowed */
        Py_DECREF(control);
        if (!slot) {
            if (PyErr_Occurred()) {
                if (PyErr_ExceptionMatches(PyExc_TypeError)) PyErr_Clear();
                else { ok = -1; break; }
            }
            ok = 0;
            break;
        }
        Py_ssize_t s = PyLong_AsSsize_t(slot);
        if (s == -1 && PyErr_Occurred()) { ok = -1; break; }
        PyObject *value = direct ? slot_get(ev, f->off_value) : PyObject_GetAttr(ev, s_value);
        if (!value) { ok = direct ? 0 : -1; break; }
        double v;
        if (PyFloat_CheckExact(value)) v = PyFloat_AS_DOUBLE(value);
        else if (PyLong_Check(value) || PyFloat_Check(value)) {
            v = PyFloat_AsDouble(value);
            if (v == -1.0 && PyErr_Occurred()) { PyErr_Clear(); v = NAN; }
        } else v = NAN; /* not a number: the general way says what it is */
        if (s < 0 || s > f->n || v - v != 0.0) { Py_DECREF(value); ok = 0; break; }
        f->slot[taken] = s;
        f->val[taken] = value; /* a reference, given to the raw list or dropped */
        taken++;
    }
    Py_DECREF(seq);
    if (ok != 1) {
        for (Py_ssize_t i = 0; i < taken; i++) Py_DECREF(f->val[i]);
        if (ok < 0) return NULL;
        Py_RETURN_NONE;
    }
    for (Py_ssize_t i = 0; i < taken; i++) PyList_SetItem(f->raw, f->slot[i], f->val[i]); /* steals */
    if (bump(f) < 0 || read_raw(f) < 0) return NULL;
    return finish(f, args[1]);
}

static PyObject *floats(const double *v, Py_ssize_t n) {
    PyObject *out = PyList_New(n);
    if (!out) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *x = PyFloat_FromDouble(v[i]);
        if (!x) { Py_DECREF(out); return NULL; }
        PyList_SET_ITEM(out, i, x);
    }
    return out;
}

/* getstate() -> ([x], [d], [levels]): the filter states and button levels, for the Python side to take over */
static PyObject *Frame_getstate(Frame *f, PyObject *unused) {
    if (unready(f) < 0) return NULL;
    PyObject *xs = floats(f->x, f->nf), *ds = floats(f->d, f->nf), *ls = floats(f->lv, f->nl);
    if (!xs || !ds || !ls) { Py_XDECREF(xs); Py_XDECREF(ds); Py_XDECREF(ls); return NULL; }
    return Py_BuildValue("NNN", xs, ds, ls);
}

static PyMethodDef Frame_methods[] = {
    {"stable", (PyCFunction)Frame_stable, METH_O, "stable(limits): the steady frame (None: unclamped, a list)"},
    {"fstable", (PyCFunction)(void (*)(void))Frame_fstable, METH_FASTCALL,
     "fstable(events, limits): take the events, then the steady frame; None where they need the general way"},
    {"getstate", (PyCFunction)Frame_getstate, METH_NOARGS, "getstate() -> (values, speeds, levels)"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject FrameType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "puppet.live._frame.Frame",
    .tp_basicsize = sizeof(Frame),
    .tp_dealloc = (destructor)Frame_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_traverse = (traverseproc)Frame_traverse,
    .tp_clear = (inquiry)Frame_clear,
    .tp_free = PyObject_GC_Del,
    .tp_doc = "The steady scalar frame of one mapping at one period, compiled.",
    .tp_methods = Frame_methods,
    .tp_init = (initproc)Frame_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_frame", "The steady mapping frame, compiled (see evaluator._NativeSpec).", -1, NULL,
};

PyMODINIT_FUNC PyInit__frame(void) {
    if (PyType_Ready(&FrameType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&FrameType);
    if (PyModule_AddObject(m, "Frame", (PyObject *)&FrameType) < 0) {
        Py_DECREF(&FrameType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
