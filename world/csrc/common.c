/* What every bank shares: moving state between C and the Python objects, the
 * radio (world/rangegate.py route, for payloads held in C), a tick's input. */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#include "common.h"

/* -- Python attribute helpers ------------------------------------------- */

int get_long(PyObject *o, const char *name, long *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *out = PyLong_AsLong(v);
    Py_DECREF(v);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

int get_int(PyObject *o, const char *name, int *out) {
    long v;
    if (get_long(o, name, &v) < 0) return -1;
    *out = (int)v;
    return 0;
}

int get_double(PyObject *o, const char *name, double *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

int get_bool(PyObject *o, const char *name, int *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *out = PyObject_IsTrue(v);
    Py_DECREF(v);
    return *out < 0 ? -1 : 0;
}

int get_sub(PyObject *o, const char *name, PyObject **out) {
    *out = PyObject_GetAttrString(o, name);
    return *out == NULL ? -1 : 0;
}

int set_obj(PyObject *o, const char *name, PyObject *v) {
    if (v == NULL) return -1;
    int r = PyObject_SetAttrString(o, name, v);
    Py_DECREF(v);
    return r;
}

int set_long(PyObject *o, const char *name, long v) {
    return set_obj(o, name, PyLong_FromLong(v));
}

/* -- random.Random <-> MT ------------------------------------------------ */

int mt_load(MT *mt, PyObject *rng) {
    PyObject *st = PyObject_CallMethod(rng, "getstate", NULL);
    if (st == NULL) return -1;
    int ok = -1;
    PyObject *words = PyTuple_Check(st) && PyTuple_GET_SIZE(st) == 3 ? PyTuple_GET_ITEM(st, 1) : NULL;
    PyObject *gauss = words ? PyTuple_GET_ITEM(st, 2) : NULL;
    if (words == NULL || !PyTuple_Check(words) || PyTuple_GET_SIZE(words) != MT_N + 1) {
        PyErr_SetString(PyExc_ValueError, "not a random.Random state");
    } else if (gauss != Py_None) {
        /* gauss() keeps a spare normal: the controllers never call it */
        PyErr_SetString(PyExc_ValueError, "a stream with a pending gauss() value");
    } else {
        ok = 0;
        for (int i = 0; i < MT_N; i++) {
            mt->state[i] = (uint32_t)PyLong_AsUnsignedLong(PyTuple_GET_ITEM(words, i));
        }
        mt->index = (int)PyLong_AsLong(PyTuple_GET_ITEM(words, MT_N));
        if (PyErr_Occurred()) ok = -1;
    }
    Py_DECREF(st);
    return ok;
}

int mt_store(const MT *mt, PyObject *rng) {
    PyObject *words = PyTuple_New(MT_N + 1);
    if (words == NULL) return -1;
    for (int i = 0; i < MT_N; i++) PyTuple_SET_ITEM(words, i, PyLong_FromUnsignedLong(mt->state[i]));
    PyTuple_SET_ITEM(words, MT_N, PyLong_FromLong(mt->index));
    PyObject *st = Py_BuildValue("(iNO)", 3, words, Py_None);
    if (st == NULL) return -1;
    PyObject *r = PyObject_CallMethod(rng, "setstate", "(O)", st);
    Py_DECREF(st);
    if (r == NULL) return -1;
    Py_DECREF(r);
    return 0;
}

/* -- walk and DMVD <-> their Python objects ------------------------------ */

int walkp_load(WalkP *p, PyObject *walk, PyObject *cos, PyObject *sin) {
    PyObject *wp = NULL;
    long rate;
    double rot, straight;
    if (get_double(walk, "_v", &p->v) < 0 || get_double(walk, "_hard", &p->hard) < 0
        || get_double(walk, "_soft", &p->soft) < 0 || get_double(walk, "_none", &p->none) < 0
        || get_double(walk, "_cone", &p->cone) < 0 || get_long(walk, "tick_rate", &rate) < 0
        || get_sub(walk, "p", &wp) < 0) return -1;
    int bad = get_double(wp, "avoid_length", &p->avoid_length) < 0
              || get_double(wp, "rotate_max_s", &rot) < 0
              || get_double(wp, "straight_mean_s", &straight) < 0;
    double maxv = 0.0;
    bad = bad || get_double(wp, "max_speed", &maxv) < 0;
    Py_DECREF(wp);
    if (bad) return -1;
    if (maxv != p->v) {    /* wheels_towards reads p.max_speed, step _v: one value */
        PyErr_SetString(PyExc_ValueError, "walk _v differs from p.max_speed");
        return -1;
    }
    p->rotate_max_ticks = rot * (double)rate;
    p->straight_mean_ticks = straight * (double)rate;
    for (int i = 0; i < PROX; i++) {
        p->cos[i] = PyFloat_AsDouble(PyTuple_GetItem(cos, i));
        p->sin[i] = PyFloat_AsDouble(PyTuple_GetItem(sin, i));
    }
    return PyErr_Occurred() ? -1 : 0;
}

int walk_load(Walk *w, PyObject *walk) {
    return (get_int(walk, "state", &w->state) < 0 || get_int(walk, "turn", &w->turn) < 0
            || get_int(walk, "direction", &w->direction) < 0
            || get_long(walk, "remaining", &w->remaining) < 0) ? -1 : 0;
}

int walk_store(const Walk *w, PyObject *walk) {
    return (set_long(walk, "state", w->state) < 0 || set_long(walk, "turn", w->turn) < 0
            || set_long(walk, "direction", w->direction) < 0
            || set_long(walk, "remaining", w->remaining) < 0) ? -1 : 0;
}

int dmvdp_load(DmvdP *p, PyObject *dmvd) {
    PyObject *dp = NULL;
    long rate;
    double explore;
    if (get_long(dmvd, "tick_rate", &rate) < 0 || get_bool(dmvd, "_majority", &p->majority) < 0
        || get_bool(dmvd, "_two", &p->two) < 0 || get_sub(dmvd, "p", &dp) < 0) return -1;
    int bad = get_double(dp, "explore_mean_s", &explore) < 0
              || get_double(dp, "dissemination_g_s", &p->g_s) < 0
              || get_bool(dp, "quality_floor", &p->quality_floor) < 0;
    Py_DECREF(dp);
    if (bad) return -1;
    p->tick_rate = (double)rate;
    p->explore_mean_ticks = explore * (double)rate;
    return 0;
}

int dmvd_load(Dmvd *d, PyObject *dmvd) {
    if (get_int(dmvd, "opinion", &d->opinion) < 0 || get_int(dmvd, "state", &d->state) < 0
        || get_int(dmvd, "bouts", &d->bouts) < 0 || get_long(dmvd, "remaining", &d->remaining) < 0
        || get_long(dmvd, "t_o", &d->t_o) < 0 || get_long(dmvd, "t_e", &d->t_e) < 0
        || get_double(dmvd, "quality", &d->quality) < 0) return -1;
    PyObject *heard = PyObject_GetAttrString(dmvd, "heard");
    if (heard == NULL) return -1;
    d->nheard = 0;
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    int bad = !PyDict_Check(heard);
    while (!bad && PyDict_Next(heard, &pos, &key, &value)) {
        bad = dmvd_hear(d, (int)PyLong_AsLong(key), (int)PyLong_AsLong(value)) < 0;
    }
    Py_DECREF(heard);
    PyObject *two = PyObject_GetAttrString(dmvd, "last_two");
    if (two == NULL) return -1;
    d->ntwo = 0;
    if (!PyList_Check(two) || PyList_GET_SIZE(two) > 2) bad = 1;
    for (Py_ssize_t i = 0; !bad && i < PyList_GET_SIZE(two); i++) {
        PyObject *pair = PyList_GET_ITEM(two, i);
        d->two_id[i] = (int)PyLong_AsLong(PyTuple_GetItem(pair, 0));
        d->two_op[i] = (int)PyLong_AsLong(PyTuple_GetItem(pair, 1));
        d->ntwo++;
    }
    Py_DECREF(two);
    if (bad && !PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "unexpected DMVD state");
    return (bad || PyErr_Occurred()) ? -1 : 0;
}

int dmvd_store(const Dmvd *d, PyObject *dmvd) {
    if (set_long(dmvd, "opinion", d->opinion) < 0 || set_long(dmvd, "state", d->state) < 0
        || set_long(dmvd, "bouts", d->bouts) < 0 || set_long(dmvd, "remaining", d->remaining) < 0
        || set_long(dmvd, "t_o", d->t_o) < 0 || set_long(dmvd, "t_e", d->t_e) < 0
        || set_obj(dmvd, "quality", PyFloat_FromDouble(d->quality)) < 0) return -1;
    PyObject *heard = PyDict_New();
    if (heard == NULL) return -1;
    for (int i = 0; i < d->nheard; i++) {
        PyObject *k = PyLong_FromLong(d->heard_id[i]), *v = PyLong_FromLong(d->heard_op[i]);
        int r = (k && v) ? PyDict_SetItem(heard, k, v) : -1;
        Py_XDECREF(k);
        Py_XDECREF(v);
        if (r < 0) { Py_DECREF(heard); return -1; }
    }
    if (set_obj(dmvd, "heard", heard) < 0) return -1;
    PyObject *two = PyList_New(d->ntwo);
    if (two == NULL) return -1;
    for (int i = 0; i < d->ntwo; i++) {
        PyList_SET_ITEM(two, i, Py_BuildValue("(ii)", d->two_id[i], d->two_op[i]));
    }
    return set_obj(dmvd, "last_two", two);
}

/* -- the radio ----------------------------------------------------------- */


int radio_init(Radio *r, Py_ssize_t n) {
    memset(r, 0, sizeof(*r));
    r->n = n;
    r->tick = -2;
    r->muted = calloc(n ? n : 1, 1);
    r->sending = calloc(n ? n : 1, 1);
    r->start = calloc(n + 1, sizeof(Py_ssize_t));
    r->count = calloc(n + 1, sizeof(Py_ssize_t));
    if (!r->muted || !r->sending || !r->start || !r->count) { PyErr_NoMemory(); return -1; }
    return 0;
}

void radio_free(Radio *r) {
    free(r->a); free(r->b); free(r->d); free(r->muted); free(r->sending);
    free(r->start); free(r->src); free(r->tmp_src); free(r->tmp_dst); free(r->count);
}

/* keep tick t's pairs, muted and senders for the delivery at t + 1 */
int radio_send(Radio *r, long tick, const int64_t *a, const int64_t *b, const double *d,
                      Py_ssize_t npairs, const uint8_t *down, const uint8_t *sending) {
    if (npairs > r->cappairs) {
        Py_ssize_t cap = npairs + npairs / 2 + 16;
        int64_t *na = realloc(r->a, cap * sizeof(int64_t));
        if (na) r->a = na;
        int64_t *nb = realloc(r->b, cap * sizeof(int64_t));
        if (nb) r->b = nb;
        double *nd = realloc(r->d, cap * sizeof(double));
        if (nd) r->d = nd;
        if (!na || !nb || !nd) { PyErr_NoMemory(); return -1; }
        r->cappairs = cap;
    }
    if (npairs) {      /* (memcpy with a NULL buffer is undefined even for 0 bytes) */
        memcpy(r->a, a, npairs * sizeof(int64_t));
        memcpy(r->b, b, npairs * sizeof(int64_t));
        memcpy(r->d, d, npairs * sizeof(double));
    }
    r->npairs = npairs;
    memcpy(r->muted, down, r->n);
    memcpy(r->sending, sending, r->n);
    r->tick = tick;
    return 0;
}

/* (major, minor) pairs into buckets by major, each bucket ascending by minor
 * (buckets are a robot's few neighbours: insertion sort). ``out_minor`` gets
 * the minors in that order, ``start`` the n + 1 bucket offsets. */
void bucket_sort(Py_ssize_t n, const int32_t *major, const int32_t *minor, Py_ssize_t m,
                        Py_ssize_t *count, Py_ssize_t *start, int32_t *out_minor) {
    memset(count, 0, (n + 1) * sizeof(Py_ssize_t));
    for (Py_ssize_t i = 0; i < m; i++) count[major[i]]++;
    start[0] = 0;
    for (Py_ssize_t k = 0; k < n; k++) start[k + 1] = start[k] + count[k];
    for (Py_ssize_t k = 0; k < n; k++) count[k] = start[k];
    for (Py_ssize_t i = 0; i < m; i++) out_minor[count[major[i]]++] = minor[i];
    for (Py_ssize_t k = 0; k < n; k++) {
        int32_t *s = out_minor + start[k];
        Py_ssize_t len = start[k + 1] - start[k];
        for (Py_ssize_t i = 1; i < len; i++) {
            int32_t v = s[i];
            Py_ssize_t j = i;
            while (j > 0 && s[j - 1] > v) { s[j] = s[j - 1]; j--; }
            s[j] = v;
        }
    }
}

/* The deliveries at ``tick`` of what was sent at tick - 1 (none for any other
 * tick): route()'s rules, with its one rng.random(k) over the deliveries in
 * (sender, receiver) order when drop > 0. */
int radio_deliver(Radio *r, long tick, double range, long period, double drop,
                         PyObject *rng) {
    Py_ssize_t n = r->n;
    memset(r->start, 0, (n + 1) * sizeof(Py_ssize_t));
    long sent = r->tick;
    r->tick = -2;
    if (sent != tick - 1) return 0;
    if (period > 1 && sent % period) return 0;
    Py_ssize_t m = 0, need = 2 * r->npairs;
    if (need > r->capdel) {
        Py_ssize_t cap = need + need / 2 + 16;
        int32_t *a = realloc(r->tmp_src, cap * sizeof(int32_t));
        if (a) r->tmp_src = a;
        int32_t *b = realloc(r->tmp_dst, cap * sizeof(int32_t));
        if (b) r->tmp_dst = b;
        int32_t *c = realloc(r->src, cap * sizeof(int32_t));
        if (c) r->src = c;
        if (!a || !b || !c) { PyErr_NoMemory(); return -1; }
        r->capdel = cap;
    }
    const uint8_t *snd = r->sending, *mute = r->muted;
    for (Py_ssize_t p = 0; p < r->npairs; p++) {
        if (!(r->d[p] <= range)) continue;
        int32_t i = (int32_t)r->a[p], j = (int32_t)r->b[p];
        if (snd[i] && !mute[i] && !mute[j]) { r->tmp_src[m] = i; r->tmp_dst[m] = j; m++; }
        if (snd[j] && !mute[j] && !mute[i]) { r->tmp_src[m] = j; r->tmp_dst[m] = i; m++; }
    }
    if (m == 0) return 0;
    if (drop > 0.0) {
        /* (sender, receiver) order: bucket by sender, receivers ascending */
        bucket_sort(n, r->tmp_src, r->tmp_dst, m, r->count, r->start, r->src);
        PyObject *draws = PyObject_CallMethod(rng, "random", "n", m);
        if (draws == NULL) return -1;
        Py_buffer view;
        if (PyObject_GetBuffer(draws, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) {
            Py_DECREF(draws);
            return -1;
        }
        if (view.len != (Py_ssize_t)(m * sizeof(double)) || view.itemsize != 8) {
            PyBuffer_Release(&view);
            Py_DECREF(draws);
            PyErr_SetString(PyExc_ValueError, "rng.random(k) is not k float64");
            return -1;
        }
        const double *u = view.buf;
        Py_ssize_t kept = 0, k = 0;
        for (Py_ssize_t s = 0; s < n; s++) {
            for (Py_ssize_t q = r->start[s]; q < r->start[s + 1]; q++, k++) {
                if (u[k] >= drop) { r->tmp_src[kept] = (int32_t)s; r->tmp_dst[kept] = r->src[q]; kept++; }
            }
        }
        PyBuffer_Release(&view);
        Py_DECREF(draws);
        m = kept;
        if (m == 0) { memset(r->start, 0, (n + 1) * sizeof(Py_ssize_t)); return 0; }
    }
    bucket_sort(n, r->tmp_dst, r->tmp_src, m, r->count, r->start, r->src);
    return 0;
}

/* -- buffers -------------------------------------------------------------- */


int buf_get(Buf *b, PyObject *o, Py_ssize_t itemsize, Py_ssize_t count, const char *what,
                   int writable) {
    b->held = 0;
    if (PyObject_GetBuffer(o, &b->v, PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    b->held = 1;
    if (b->v.len != itemsize * count) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd bytes, got %zd", what,
                     itemsize * count, b->v.len);
        return -1;
    }
    return 0;
}

void buf_release(Buf *b) {
    if (b->held) PyBuffer_Release(&b->v);
    b->held = 0;
}


/* -- one tick's input, the same for every bank ----------------------------- */

int step_in_parse(StepIn *in, PyObject *args, Py_ssize_t n) {
    PyObject *o_codes, *o_prox, *o_near, *o_down, *o_a, *o_b, *o_d;
    memset(in, 0, sizeof(*in));
    if (!PyArg_ParseTuple(args, "lOOOOOOOO", &in->tick, &o_codes, &o_prox, &o_near, &o_down,
                          &o_a, &o_b, &o_d, &in->rng)) return -1;
    if (buf_get(&in->codes, o_codes, 8, n, "codes", 0) < 0
        || buf_get(&in->prox, o_prox, 8, n * PROX, "prox", 0) < 0) return -1;
    if (PyObject_GetBuffer(o_near, &in->nearb.v, PyBUF_C_CONTIGUOUS) < 0) return -1;
    in->nearb.held = 1;
    if (in->nearb.v.len % 8) { PyErr_SetString(PyExc_ValueError, "near: int64"); return -1; }
    if (buf_get(&in->down, o_down, 1, n, "down", 0) < 0) return -1;
    if (PyObject_GetBuffer(o_a, &in->a.v, PyBUF_C_CONTIGUOUS) < 0) return -1;
    in->a.held = 1;
    in->npairs = in->a.v.len / 8;
    if (buf_get(&in->b, o_b, 8, in->npairs, "b", 0) < 0
        || buf_get(&in->d, o_d, 8, in->npairs, "d", 0) < 0) return -1;
    in->rows = calloc(n ? n : 1, sizeof(double *));
    if (in->rows == NULL) { PyErr_NoMemory(); return -1; }
    const int64_t *near = in->nearb.v.buf;
    const double *pbase = in->prox.v.buf;
    for (Py_ssize_t i = 0; i < in->nearb.v.len / 8; i++) {
        if (near[i] < 0 || near[i] >= n) { PyErr_SetString(PyExc_IndexError, "near"); return -1; }
        in->rows[near[i]] = pbase + near[i] * PROX;
    }
    in->code = in->codes.v.buf;
    in->dn = in->down.v.buf;
    return 0;
}

void step_in_release(StepIn *in) {
    free(in->rows);
    in->rows = NULL;
    buf_release(&in->codes); buf_release(&in->prox); buf_release(&in->nearb);
    buf_release(&in->down); buf_release(&in->a); buf_release(&in->b); buf_release(&in->d);
}

/* a Telemetry (a NamedTuple: a tuple subclass without a dict) built as
 * tuple.__new__(Telemetry, ...) builds it; steals ``alpha`` and ``final`` */
PyObject *make_telemetry(PyTypeObject *type, int op, int role, long s, PyObject *alpha,
                         PyObject *final) {
    PyObject *t = alpha && final ? type->tp_alloc(type, 5) : NULL;
    if (t == NULL) { Py_XDECREF(alpha); Py_XDECREF(final); return NULL; }
    PyTuple_SET_ITEM(t, 0, PyLong_FromLong(op));
    PyTuple_SET_ITEM(t, 1, PyLong_FromLong(role));
    PyTuple_SET_ITEM(t, 2, PyLong_FromLong(s));
    PyTuple_SET_ITEM(t, 3, alpha);
    PyTuple_SET_ITEM(t, 4, final);
    return t;
}

PyObject *g_hypot = NULL;

int hypot_below_py(double sx, double sy, double limit) {
    PyObject *h = PyObject_CallFunction(g_hypot, "dd", sx, sy);
    if (h == NULL) return -1;
    double v = PyFloat_AsDouble(h);
    Py_DECREF(h);
    if (v == -1.0 && PyErr_Occurred()) return -1;
    return v < limit;
}

/* who broadcast at the last tick stepped (1 per robot), for tests and observers */
PyObject *radio_sent(const Radio *r) {
    return PyBytes_FromStringAndSize((const char *)r->sending, r->n);
}

/* (wheels bytes, reported): what every bank's step returns */
PyObject *step_result(const double *wheels, Py_ssize_t n, PyObject *reported) {
    PyObject *w = PyBytes_FromStringAndSize((const char *)wheels, n * 2 * sizeof(double));
    if (w == NULL) return NULL;
    PyObject *result = PyTuple_Pack(2, w, reported);
    Py_DECREF(w);
    return result;
}

/* a bank's type, readied and added to the module as ``name`` */
int add_type(PyObject *m, PyTypeObject *type, const char *name) {
    if (PyType_Ready(type) < 0) return -1;
    Py_INCREF(type);
    if (PyModule_AddObject(m, name, (PyObject *)type) < 0) {
        Py_DECREF(type);
        return -1;
    }
    return 0;
}
