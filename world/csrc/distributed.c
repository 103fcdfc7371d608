/* The distributed controllers (agent/controllers/distributed.py:
 * DistributedController with its Confidence and RelayTable), every robot of a
 * run in one object, bit for bit, and the radio between them.
 *
 * Built like SwarmBank (swarm.c): from the run's Python controllers (their
 * state and random streams imported, so construction and its draws stay
 * Python), ``step`` steps every robot of a tick, ``load(k, ctrl)`` takes a
 * respawned robot's controller, ``store(k, ctrl)`` puts the state back.
 *
 * Payloads are held here as structs, double-buffered: what a robot hears at
 * tick t is what was sent at t - 1. Every robot that is up sends (a
 * distributed payload is never None or {}): {"m": 1} (a member exploring),
 * {"m": 1, "o": opinion, "d": bout} (a member disseminating) or
 * {"m": 0, "r": [[id, op, age], ...]} (a relay, its table after the update).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#include "common.h"
#include "parts.h"

/* A relay table of more slots steps in Python (native_tick.py refuses it, by
 * the module's DISTRIBUTED_RELAY_CAP): the buffers are n * slots entries. */
#define RELAY_CAP 64

enum { PL_NONE = 0, PL_MEMBER = 1, PL_DISS = 2, PL_RELAY = 3 };

typedef struct {
    long stamp;         /* age - now (RelayTable's stamp) */
    int rid, op;
} Entry;

/* DistributedController.seen: member id -> (bout, opinion), a dict in
 * insertion order (an update of a key keeps its place, as a dict does); an
 * open-addressing index over it for the lookups. */
typedef struct {
    int n, cap;
    int *id, *op;
    long *bout;
    int hcap;           /* a power of two, > 2 n; 0: none yet */
    int *slot;          /* index + 1 into id/op/bout, 0: empty */
} Seen;

typedef struct {
    /* DistributedController */
    int member;
    long role_remaining;
    int virtual_op;
    int has_last;       /* last_tick is not None */
    long last_tick;
    /* Confidence */
    double alpha;
    long s, below;
    int settled;
    int nevents, capevents;
    long *events;       /* the s of each ("s_i", s) event, in order */
    /* RelayTable */
    long now;
    int ntable;         /* entries in table[k * tcap ...], in the dict's order */
    Seen seen;
} Dist;

typedef struct {
    double role_mean_ticks;   /* dp.role_mean_s * tick_rate */
    double p_step;
    double gamma, step, hold_ticks;   /* Confidence's _gamma, _step, hold_ticks */
    long s_max, fixed_s;
    int virtual_opinion, per_tick;
    int slots;
    long max_age;             /* RelayTable.max_age */
} DistP;

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    int tcap;                    /* entries per robot: min(slots, n) */
    MT *mt;
    Walk *walk;
    Dmvd *dmvd;
    Dist *dist;
    Entry *table;                /* n * tcap */
    WalkP wp;
    DmvdP dp;
    DistP p;
    Radio radio;
    double range, drop;
    long period;
    int role_dm, role_relay;
    PyTypeObject *telemetry;
    PyObject *hypot;
    /* this tick's payloads, then the last tick's (what the radio delivers) */
    uint8_t *sending;
    uint8_t *kind, *last_kind;
    int *op, *last_op;
    long *bout, *last_bout;
    int *npay, *last_npay;
    int *pay_rid, *last_pay_rid;     /* n * tcap each */
    int *pay_op, *last_pay_op;
    long *pay_age, *last_pay_age;
    /* one robot's tick, scratch */
    int *dir_id, *dir_op;            /* n */
    int *obs;                        /* n */
    uint8_t *agree;                  /* n */
    int *rel_rid, *rel_op;           /* n * tcap */
    long *rel_age;
    int *heard_id, *heard_op;        /* n + n * tcap */
    Entry *merged;                   /* n */
    int *pos;                        /* n: rid -> index in merged + 1, 0: absent */
    double *wheels;
} DistributedBank;

/* -- seen ----------------------------------------------------------------- */

static void seen_free(Seen *s) {
    free(s->id); free(s->op); free(s->bout); free(s->slot);
    memset(s, 0, sizeof(*s));
}

static inline unsigned seen_hash(int id, int hcap) {
    return ((unsigned)id * 2654435761u) & (unsigned)(hcap - 1);
}

/* the index of ``id``, or -1 */
static inline int seen_find(const Seen *s, int id) {
    if (s->hcap == 0) return -1;
    for (unsigned h = seen_hash(id, s->hcap);; h = (h + 1) & (unsigned)(s->hcap - 1)) {
        int i = s->slot[h];
        if (i == 0) return -1;
        if (s->id[i - 1] == id) return i - 1;
    }
}

static int seen_rehash(Seen *s, int hcap) {
    int *slot = calloc(hcap, sizeof(int));
    if (slot == NULL) return -1;
    free(s->slot);
    s->slot = slot;
    s->hcap = hcap;
    for (int i = 0; i < s->n; i++) {
        unsigned h = seen_hash(s->id[i], hcap);
        while (slot[h]) h = (h + 1) & (unsigned)(hcap - 1);
        slot[h] = i + 1;
    }
    return 0;
}

/* seen[id] = (bout, op): a new key goes last, an old one keeps its place */
static int seen_set(Seen *s, int id, long bout, int op) {
    int i = seen_find(s, id);
    if (i >= 0) { s->bout[i] = bout; s->op[i] = op; return 0; }
    if (s->n == s->cap) {
        int cap = s->cap ? 2 * s->cap : 16;
        int *ni = realloc(s->id, cap * sizeof(int));
        if (ni == NULL) return -1;
        s->id = ni;
        int *no = realloc(s->op, cap * sizeof(int));
        if (no == NULL) return -1;
        s->op = no;
        long *nb = realloc(s->bout, cap * sizeof(long));
        if (nb == NULL) return -1;
        s->bout = nb;
        s->cap = cap;
    }
    s->id[s->n] = id; s->op[s->n] = op; s->bout[s->n] = bout;
    s->n++;
    if (2 * s->n >= s->hcap) return seen_rehash(s, s->hcap ? 2 * s->hcap : 32);
    unsigned h = seen_hash(id, s->hcap);
    while (s->slot[h]) h = (h + 1) & (unsigned)(s->hcap - 1);
    s->slot[h] = s->n;
    return 0;
}

/* -- Confidence ------------------------------------------------------------ */

static int event_add(Dist *c, long s) {
    if (c->nevents == c->capevents) {
        int cap = c->capevents ? 2 * c->capevents : 8;
        long *e = realloc(c->events, cap * sizeof(long));
        if (e == NULL) return -1;
        c->events = e;
        c->capevents = cap;
    }
    c->events[c->nevents++] = s;
    return 0;
}

/* Confidence.update_agreements: ``agree[i]`` 1 if observation i agreed.
 * -1: out of memory. */
static int confidence_update(Dist *c, const DistP *p, const uint8_t *agree, int nobs) {
    double g = p->gamma, a = c->alpha;
    for (int i = 0; i < nobs; i++) a = agree[i] ? a + g * (1.0 - a) : a - g * a;
    c->alpha = a;
    c->settled = 0;
    if (p->fixed_s) { c->settled = 1; return 0; }
    /* 1.0 - step * s - 1e-12, left to right; below <= hold_ticks: an int
     * against a float, exact in Python and here (both far below 2^53) */
    while (c->s < p->s_max && a < 1.0 - p->step * (double)c->s - 1e-12) {
        c->below += 1;
        if ((double)c->below <= p->hold_ticks) return 0;
        c->s += 1;
        c->below = 0;
        if (event_add(c, c->s) < 0) return -1;
    }
    c->below = 0;
    c->settled = 1;
    return 0;
}

/* -- RelayTable.update ------------------------------------------------------ */

/* sorted() of (stamp, rid, op) tuples: the rids of ``merged`` are its dict's
 * keys, so they are distinct and (stamp, rid) orders them all (op is never
 * compared) */
static int entry_cmp(const void *x, const void *y) {
    const Entry *a = x, *b = y;
    if (a->stamp != b->stamp) return a->stamp < b->stamp ? -1 : 1;
    return (a->rid > b->rid) - (a->rid < b->rid);
}

static void entries_sort(Entry *e, int m) {
    if (m > 24) { qsort(e, m, sizeof(Entry), entry_cmp); return; }
    for (int i = 1; i < m; i++) {        /* a relay's few entries: insertion sort */
        Entry v = e[i];
        int j = i;
        while (j > 0 && entry_cmp(&e[j - 1], &v) > 0) { e[j] = e[j - 1]; j--; }
        e[j] = v;
    }
}

/* merged[rid] = (stamp, rid, op): a new key appended, an old one replaced */
static inline void merged_put(DistributedBank *self, int *m, int rid, long stamp, int op) {
    int i = self->pos[rid];
    if (i == 0) { i = ++*m; self->pos[rid] = i; }
    self->merged[i - 1].stamp = stamp;
    self->merged[i - 1].rid = rid;
    self->merged[i - 1].op = op;
}

/* robot k's table after this tick's news (``ndir`` direct (id, op), ``nrel``
 * relayed [id, op, age]); its payload is the table itself */
static void relay_update(DistributedBank *self, Py_ssize_t k, int ndir, int nrel) {
    Dist *c = &self->dist[k];
    Entry *table = self->table + k * self->tcap;
    long now = c->now = c->now + 1;
    if (!(ndir || nrel || c->ntable)) return;
    int m = 0;
    for (int i = 0; i < c->ntable; i++) merged_put(self, &m, table[i].rid, table[i].stamp, table[i].op);
    long hop = 1 - now;
    int own = (int)k;
    for (int i = 0; i < nrel; i++) {
        int rid = self->rel_rid[i];
        long stamp = self->rel_age[i] + hop;
        int old = self->pos[rid];
        /* (old is None or stamp < old[0]) and rid != own_id: a tie keeps the first */
        if ((old == 0 || stamp < self->merged[old - 1].stamp) && rid != own)
            merged_put(self, &m, rid, stamp, self->rel_op[i]);
    }
    long stamp = -now;
    for (int i = 0; i < ndir; i++) merged_put(self, &m, self->dir_id[i], stamp, self->dir_op[i]);
    for (int i = 0; i < m; i++) self->pos[self->merged[i].rid] = 0;
    entries_sort(self->merged, m);
    int top = m < self->p.slots ? m : self->p.slots;      /* [:slots] */
    long oldest = self->p.max_age - now;
    while (top && self->merged[top - 1].stamp > oldest) top--;
    memcpy(table, self->merged, top * sizeof(Entry));
    c->ntable = top;
}

/* -- the bank --------------------------------------------------------------- */

static void dist_free_one(Dist *c) {
    free(c->events);
    seen_free(&c->seen);
    c->events = NULL;
    c->nevents = c->capevents = 0;
}

static void dist_dealloc(DistributedBank *self) {
    if (self->dmvd) {
        for (Py_ssize_t k = 0; k < self->n; k++) {
            free(self->dmvd[k].heard_id);
            free(self->dmvd[k].heard_op);
        }
    }
    if (self->dist) for (Py_ssize_t k = 0; k < self->n; k++) dist_free_one(&self->dist[k]);
    free(self->mt); free(self->walk); free(self->dmvd); free(self->dist); free(self->table);
    free(self->sending); free(self->kind); free(self->last_kind);
    free(self->op); free(self->last_op); free(self->bout); free(self->last_bout);
    free(self->npay); free(self->last_npay); free(self->pay_rid); free(self->last_pay_rid);
    free(self->pay_op); free(self->last_pay_op); free(self->pay_age); free(self->last_pay_age);
    free(self->dir_id); free(self->dir_op); free(self->obs); free(self->agree); free(self->rel_rid);
    free(self->rel_op); free(self->rel_age); free(self->heard_id); free(self->heard_op);
    free(self->merged); free(self->pos); free(self->wheels);
    radio_free(&self->radio);
    Py_XDECREF(self->telemetry);
    Py_XDECREF(self->hypot);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int bad_state(const char *what) {
    if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "unexpected distributed state: %s", what);
    return -1;
}

/* an int attribute that may be None (last_tick) */
static int get_opt_long(PyObject *o, const char *name, int *has, long *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *has = v != Py_None;
    *out = *has ? PyLong_AsLong(v) : 0;
    Py_DECREF(v);
    return (*has && *out == -1 && PyErr_Occurred()) ? -1 : 0;
}

static int conf_load(DistributedBank *self, Dist *c, PyObject *conf) {
    if (get_double(conf, "alpha", &c->alpha) < 0 || get_long(conf, "s", &c->s) < 0
        || get_long(conf, "below", &c->below) < 0 || get_bool(conf, "settled", &c->settled) < 0)
        return -1;
    (void)self;
    PyObject *ev = PyObject_GetAttrString(conf, "events");
    if (ev == NULL) return -1;
    int bad = !PyList_Check(ev);
    for (Py_ssize_t i = 0; !bad && i < PyList_GET_SIZE(ev); i++) {
        PyObject *e = PyList_GET_ITEM(ev, i);
        bad = !PyTuple_Check(e) || PyTuple_GET_SIZE(e) != 2
              || !PyUnicode_Check(PyTuple_GET_ITEM(e, 0))
              || PyUnicode_CompareWithASCIIString(PyTuple_GET_ITEM(e, 0), "s_i") != 0
              || !PyLong_Check(PyTuple_GET_ITEM(e, 1));
        if (!bad) {
            long s = PyLong_AsLong(PyTuple_GET_ITEM(e, 1));
            bad = (s == -1 && PyErr_Occurred()) || event_add(c, s) < 0;
        }
    }
    Py_DECREF(ev);
    return bad ? bad_state("Confidence.events") : 0;
}

static int relay_load(DistributedBank *self, Py_ssize_t k, Dist *c, PyObject *relay) {
    if (get_long(relay, "now", &c->now) < 0) return -1;
    PyObject *t = PyObject_GetAttrString(relay, "table");
    if (t == NULL) return -1;
    Entry *table = self->table + k * self->tcap;
    int bad = !PyDict_Check(t) || PyDict_GET_SIZE(t) > self->tcap;
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    c->ntable = 0;
    while (!bad && PyDict_Next(t, &pos, &key, &value)) {
        if (!PyTuple_Check(value) || PyTuple_GET_SIZE(value) != 3) { bad = 1; break; }
        long stamp = PyLong_AsLong(PyTuple_GET_ITEM(value, 0));
        long rid = PyLong_AsLong(PyTuple_GET_ITEM(value, 1));
        long op = PyLong_AsLong(PyTuple_GET_ITEM(value, 2));
        long kk = PyLong_AsLong(key);
        bad = PyErr_Occurred() || rid != kk || rid < 0 || rid >= self->n || op < 0 || op > 1;
        if (!bad) {
            table[c->ntable].stamp = stamp;
            table[c->ntable].rid = (int)rid;
            table[c->ntable].op = (int)op;
            c->ntable++;
        }
    }
    Py_DECREF(t);
    return bad ? bad_state("RelayTable.table") : 0;
}

static int seen_load(Dist *c, PyObject *ctrl) {
    PyObject *d = PyObject_GetAttrString(ctrl, "seen");
    if (d == NULL) return -1;
    int bad = !PyDict_Check(d);
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    while (!bad && PyDict_Next(d, &pos, &key, &value)) {
        if (!PyTuple_Check(value) || PyTuple_GET_SIZE(value) != 2) { bad = 1; break; }
        long id = PyLong_AsLong(key);
        long bout = PyLong_AsLong(PyTuple_GET_ITEM(value, 0));
        long op = PyLong_AsLong(PyTuple_GET_ITEM(value, 1));
        bad = PyErr_Occurred() || id < 0 || id > INT32_MAX || seen_set(&c->seen, (int)id, bout, (int)op) < 0;
    }
    Py_DECREF(d);
    return bad ? bad_state("seen") : 0;
}

/* robot k's state from its Python DistributedController */
static int dist_load_one(DistributedBank *self, Py_ssize_t k, PyObject *ctrl) {
    PyObject *rng = NULL, *walk = NULL, *dmvd = NULL, *conf = NULL, *relay = NULL;
    int r = -1;
    Dist *c = &self->dist[k];
    dist_free_one(c);
    memset(c, 0, sizeof(*c));
    if (get_sub(ctrl, "rng", &rng) < 0 || get_sub(ctrl, "walk", &walk) < 0
        || get_sub(ctrl, "dmvd", &dmvd) < 0 || get_sub(ctrl, "confidence", &conf) < 0
        || get_sub(ctrl, "relay", &relay) < 0) goto done;
    PyObject *wrng = PyObject_GetAttrString(walk, "rng"), *drng = PyObject_GetAttrString(dmvd, "rng");
    int same = wrng == rng && drng == rng;
    Py_XDECREF(wrng);
    Py_XDECREF(drng);
    if (!same) {
        PyErr_SetString(PyExc_ValueError, "walk and DMVD must draw from the controller's stream");
        goto done;
    }
    long id;
    int per_tick;
    if (get_long(ctrl, "id", &id) < 0 || get_bool(ctrl, "per_tick", &per_tick) < 0) goto done;
    if (id != k || per_tick != self->p.per_tick) {
        PyErr_SetString(PyExc_ValueError, "robot k's controller must have id k and the run's alpha_update");
        goto done;
    }
    if (mt_load(&self->mt[k], rng) < 0 || walk_load(&self->walk[k], walk) < 0
        || dmvd_load(&self->dmvd[k], dmvd) < 0) goto done;
    if (get_bool(ctrl, "member", &c->member) < 0 || get_long(ctrl, "role_remaining", &c->role_remaining) < 0
        || get_int(ctrl, "virtual", &c->virtual_op) < 0
        || get_opt_long(ctrl, "last_tick", &c->has_last, &c->last_tick) < 0) goto done;
    if (conf_load(self, c, conf) < 0 || relay_load(self, k, c, relay) < 0 || seen_load(c, ctrl) < 0)
        goto done;
    r = 0;
done:
    Py_XDECREF(rng); Py_XDECREF(walk); Py_XDECREF(dmvd); Py_XDECREF(conf); Py_XDECREF(relay);
    return r;
}

/* the run's parameters, from robot 0 (every robot has the run's) */
static int distp_load(DistP *p, PyObject *ctrl) {
    PyObject *dp = NULL, *conf = NULL, *relay = NULL;
    long rate, slots;
    double role_mean_s;
    int r = -1;
    if (get_sub(ctrl, "dp", &dp) < 0 || get_sub(ctrl, "confidence", &conf) < 0
        || get_sub(ctrl, "relay", &relay) < 0) goto done;
    if (get_long(ctrl, "tick_rate", &rate) < 0 || get_bool(ctrl, "per_tick", &p->per_tick) < 0
        || get_double(dp, "role_mean_s", &role_mean_s) < 0 || get_double(dp, "p_step", &p->p_step) < 0
        || get_bool(dp, "virtual_opinion", &p->virtual_opinion) < 0
        || get_long(dp, "fixed_s", &p->fixed_s) < 0
        || get_double(conf, "_gamma", &p->gamma) < 0 || get_double(conf, "_step", &p->step) < 0
        || get_double(conf, "hold_ticks", &p->hold_ticks) < 0 || get_long(conf, "_s_max", &p->s_max) < 0
        || get_long(relay, "slots", &slots) < 0 || get_long(relay, "max_age", &p->max_age) < 0) goto done;
    if (slots < 1 || slots > RELAY_CAP) {
        PyErr_Format(PyExc_ValueError, "relay_slots = %ld: the compiled tick holds 1 to %d",
                     slots, RELAY_CAP);
        goto done;
    }
    p->slots = (int)slots;
    p->role_mean_ticks = role_mean_s * (double)rate;    /* role_mean_s * tick_rate: float * int */
    r = 0;
done:
    Py_XDECREF(dp); Py_XDECREF(conf); Py_XDECREF(relay);
    return r;
}

static int dist_init(DistributedBank *self, PyObject *args, PyObject *kw) {
    static char *names[] = {"controllers", "cos", "sin", "telemetry", "role_dm", "comm_range",
                            "drop", "period", "hypot", "role_relay", NULL};
    PyObject *ctrls, *cos, *sin, *tel, *hyp;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O!O!O!O!iddlOi", names, &PyList_Type, &ctrls,
                                     &PyTuple_Type, &cos, &PyTuple_Type, &sin, &PyType_Type, &tel,
                                     &self->role_dm, &self->range, &self->drop, &self->period, &hyp,
                                     &self->role_relay))
        return -1;
    if (PyTuple_GET_SIZE(cos) != PROX || PyTuple_GET_SIZE(sin) != PROX) {
        PyErr_SetString(PyExc_ValueError, "cos and sin need 24 values");
        return -1;
    }
    Py_ssize_t n = self->n = PyList_GET_SIZE(ctrls);
    Py_INCREF(tel);
    self->telemetry = (PyTypeObject *)tel;
    Py_INCREF(hyp);
    self->hypot = hyp;
    if (n > INT32_MAX / (RELAY_CAP + 1)) {
        PyErr_SetString(PyExc_ValueError, "too many robots");
        return -1;
    }
    if (n > 0) {
        PyObject *c0 = PyList_GET_ITEM(ctrls, 0), *walk = NULL, *dmvd = NULL;
        int bad = get_sub(c0, "walk", &walk) < 0 || get_sub(c0, "dmvd", &dmvd) < 0
                  || walkp_load(&self->wp, walk, cos, sin) < 0 || dmvdp_load(&self->dp, dmvd) < 0
                  || distp_load(&self->p, c0) < 0;
        Py_XDECREF(walk);
        Py_XDECREF(dmvd);
        if (bad) return -1;
    } else {
        self->p.slots = 1;
    }
    Py_ssize_t nn = n ? n : 1;
    /* a table holds distinct ids other than its own robot's: at most n - 1 */
    int tcap = self->tcap = self->p.slots < nn ? self->p.slots : (int)nn;
    Py_ssize_t nt = nn * tcap;
    self->mt = calloc(nn, sizeof(MT));
    self->walk = calloc(nn, sizeof(Walk));
    self->dmvd = calloc(nn, sizeof(Dmvd));
    self->dist = calloc(nn, sizeof(Dist));
    self->table = calloc(nt, sizeof(Entry));
    self->sending = calloc(nn, 1);
    self->kind = calloc(nn, 1);
    self->last_kind = calloc(nn, 1);
    self->op = calloc(nn, sizeof(int));
    self->last_op = calloc(nn, sizeof(int));
    self->bout = calloc(nn, sizeof(long));
    self->last_bout = calloc(nn, sizeof(long));
    self->npay = calloc(nn, sizeof(int));
    self->last_npay = calloc(nn, sizeof(int));
    self->pay_rid = calloc(nt, sizeof(int));
    self->last_pay_rid = calloc(nt, sizeof(int));
    self->pay_op = calloc(nt, sizeof(int));
    self->last_pay_op = calloc(nt, sizeof(int));
    self->pay_age = calloc(nt, sizeof(long));
    self->last_pay_age = calloc(nt, sizeof(long));
    self->dir_id = calloc(nn, sizeof(int));
    self->dir_op = calloc(nn, sizeof(int));
    self->obs = calloc(nn, sizeof(int));
    self->agree = calloc(nn, 1);
    self->rel_rid = calloc(nt, sizeof(int));
    self->rel_op = calloc(nt, sizeof(int));
    self->rel_age = calloc(nt, sizeof(long));
    self->heard_id = calloc(nn + nt, sizeof(int));
    self->heard_op = calloc(nn + nt, sizeof(int));
    self->merged = calloc(nn, sizeof(Entry));
    self->pos = calloc(nn, sizeof(int));
    self->wheels = calloc(2 * nn, sizeof(double));
    if (!self->mt || !self->walk || !self->dmvd || !self->dist || !self->table || !self->sending
        || !self->kind || !self->last_kind || !self->op || !self->last_op || !self->bout
        || !self->last_bout || !self->npay || !self->last_npay || !self->pay_rid
        || !self->last_pay_rid || !self->pay_op || !self->last_pay_op || !self->pay_age
        || !self->last_pay_age || !self->dir_id || !self->dir_op || !self->obs || !self->agree || !self->rel_rid
        || !self->rel_op || !self->rel_age || !self->heard_id || !self->heard_op || !self->merged
        || !self->pos || !self->wheels) {
        PyErr_NoMemory();
        return -1;
    }
    if (radio_init(&self->radio, n) < 0) return -1;
    for (Py_ssize_t k = 0; k < n; k++) {
        if (dist_load_one(self, k, PyList_GET_ITEM(ctrls, k)) < 0) return -1;
    }
    return 0;
}

static PyObject *dist_load(DistributedBank *self, PyObject *args) {
    Py_ssize_t k;
    PyObject *ctrl;
    if (!PyArg_ParseTuple(args, "nO", &k, &ctrl)) return NULL;
    if (k < 0 || k >= self->n) return PyErr_Format(PyExc_IndexError, "robot %zd", k);
    if (dist_load_one(self, k, ctrl) < 0) return NULL;
    Py_RETURN_NONE;
}

static int conf_store(const Dist *c, PyObject *conf) {
    if (set_obj(conf, "alpha", PyFloat_FromDouble(c->alpha)) < 0 || set_long(conf, "s", c->s) < 0
        || set_long(conf, "below", c->below) < 0
        || set_obj(conf, "settled", PyBool_FromLong(c->settled)) < 0) return -1;
    PyObject *ev = PyList_New(c->nevents);
    if (ev == NULL) return -1;
    for (int i = 0; i < c->nevents; i++) {
        PyObject *e = Py_BuildValue("(sl)", "s_i", c->events[i]);
        if (e == NULL) { Py_DECREF(ev); return -1; }
        PyList_SET_ITEM(ev, i, e);
    }
    return set_obj(conf, "events", ev);
}

static int relay_store(const Dist *c, const Entry *table, PyObject *relay) {
    if (set_long(relay, "now", c->now) < 0) return -1;
    PyObject *t = PyDict_New();      /* id -> (stamp, id, op), in the table's order */
    if (t == NULL) return -1;
    for (int i = 0; i < c->ntable; i++) {
        PyObject *key = PyLong_FromLong(table[i].rid);
        PyObject *v = Py_BuildValue("(lii)", table[i].stamp, table[i].rid, table[i].op);
        int r = (key && v) ? PyDict_SetItem(t, key, v) : -1;
        Py_XDECREF(key);
        Py_XDECREF(v);
        if (r < 0) { Py_DECREF(t); return -1; }
    }
    return set_obj(relay, "table", t);
}

static int seen_store(const Seen *s, PyObject *ctrl) {
    PyObject *d = PyDict_New();      /* in insertion order, as the dict was */
    if (d == NULL) return -1;
    for (int i = 0; i < s->n; i++) {
        PyObject *key = PyLong_FromLong(s->id[i]);
        PyObject *v = Py_BuildValue("(li)", s->bout[i], s->op[i]);
        int r = (key && v) ? PyDict_SetItem(d, key, v) : -1;
        Py_XDECREF(key);
        Py_XDECREF(v);
        if (r < 0) { Py_DECREF(d); return -1; }
    }
    return set_obj(ctrl, "seen", d);
}

static PyObject *dist_store(DistributedBank *self, PyObject *args) {
    Py_ssize_t k;
    PyObject *ctrl;
    if (!PyArg_ParseTuple(args, "nO", &k, &ctrl)) return NULL;
    if (k < 0 || k >= self->n) return PyErr_Format(PyExc_IndexError, "robot %zd", k);
    PyObject *rng = NULL, *walk = NULL, *dmvd = NULL, *conf = NULL, *relay = NULL;
    PyObject *res = NULL;
    const Dist *c = &self->dist[k];
    if (get_sub(ctrl, "rng", &rng) < 0 || get_sub(ctrl, "walk", &walk) < 0
        || get_sub(ctrl, "dmvd", &dmvd) < 0 || get_sub(ctrl, "confidence", &conf) < 0
        || get_sub(ctrl, "relay", &relay) < 0) goto done;
    if (mt_store(&self->mt[k], rng) < 0 || walk_store(&self->walk[k], walk) < 0
        || dmvd_store(&self->dmvd[k], dmvd) < 0) goto done;
    if (set_obj(ctrl, "member", PyBool_FromLong(c->member)) < 0
        || set_long(ctrl, "role_remaining", c->role_remaining) < 0
        || set_long(ctrl, "virtual", c->virtual_op) < 0) goto done;
    if (c->has_last) {
        if (set_long(ctrl, "last_tick", c->last_tick) < 0) goto done;
    } else {
        Py_INCREF(Py_None);
        if (set_obj(ctrl, "last_tick", Py_None) < 0) goto done;
    }
    if (conf_store(c, conf) < 0 || relay_store(c, self->table + k * self->tcap, relay) < 0
        || seen_store(&c->seen, ctrl) < 0) goto done;
    res = Py_None;
    Py_INCREF(res);
done:
    Py_XDECREF(rng); Py_XDECREF(walk); Py_XDECREF(dmvd); Py_XDECREF(conf); Py_XDECREF(relay);
    return res;
}

/* DistributedController.step for robot k (up at this tick). Returns the
 * role, -1 on an error. */
static int dist_step_one(DistributedBank *self, Py_ssize_t k, const StepIn *in) {
    const Radio *r = &self->radio;
    const DistP *p = &self->p;
    Dist *c = &self->dist[k];
    MT *mt = &self->mt[k];
    Dmvd *dm = &self->dmvd[k];
    int tcap = self->tcap;
    long tick = in->tick;
    if (c->has_last && tick > c->last_tick + 1) c->now += tick - c->last_tick - 1;   /* a spell down */
    c->has_last = 1;
    c->last_tick = tick;
    /* the inbox, senders ascending: direct (id, op) of members disseminating,
     * relayed entries in inbox order, the observations for alpha */
    int ndir = 0, nrel = 0, nobs = 0;
    for (Py_ssize_t q = r->start[k]; q < r->start[k + 1]; q++) {
        int s = r->src[q];
        int kind = self->last_kind[s];
        if (kind == PL_RELAY) {      /* "r" in the payload: a relay never disseminates */
            const Py_ssize_t base = (Py_ssize_t)s * tcap;
            for (int i = 0; i < self->last_npay[s]; i++, nrel++) {
                self->rel_rid[nrel] = self->last_pay_rid[base + i];
                self->rel_op[nrel] = self->last_pay_op[base + i];
                self->rel_age[nrel] = self->last_pay_age[base + i];
            }
        } else if (kind == PL_DISS) {   /* "d" in the payload */
            int op = self->last_op[s];
            long bout = self->last_bout[s];
            self->dir_id[ndir] = s;
            self->dir_op[ndir] = op;
            ndir++;
            if (p->per_tick) {
                self->obs[nobs++] = op;
            } else {
                /* seen.get(id) != (bout, op): absent, or another bout or opinion */
                int i = seen_find(&c->seen, s);
                if (i < 0 || c->seen.bout[i] != bout || c->seen.op[i] != op) {
                    if (seen_set(&c->seen, s, bout, op) < 0) { PyErr_NoMemory(); return -1; }
                    self->obs[nobs++] = op;
                }
            }
        }
        /* PL_MEMBER ({"m": 1}): nothing to hear */
    }
    if (nobs || !c->settled) {
        uint8_t *agree = self->agree;
        if (p->virtual_opinion && !c->member) {
            /* a non-member compares with the last opinion heard, then takes it */
            for (int i = 0; i < nobs; i++) {
                agree[i] = self->obs[i] == c->virtual_op;
                c->virtual_op = self->obs[i];
            }
        } else {
            for (int i = 0; i < nobs; i++) agree[i] = self->obs[i] == dm->opinion;
        }
        if (confidence_update(c, p, agree, nobs) < 0) { PyErr_NoMemory(); return -1; }
    }
    c->role_remaining -= 1;
    if (c->role_remaining <= 0) {
        c->role_remaining = exp_ticks(mt, p->role_mean_ticks);
        int was = c->member;
        double x = p->p_step * (double)c->s;
        double lim = x < 1.0 ? x : 1.0;          /* min(1.0, x): 1.0 unless x is less */
        c->member = mt_random(mt) <= lim;
        if (c->member && !was) dmvd_start(dm, &self->dp, mt);
        else if (was && !c->member) c->ntable = 0;   /* relay.entries = {} */
    }
    int role;
    if (c->member) {
        int colour = ground_colour((int)in->code[k], mt);
        int nh = 0;
        if (dm->state == DISSEMINATE) {   /* direct + relayed ones not about itself */
            for (int i = 0; i < ndir; i++, nh++) {
                self->heard_id[nh] = self->dir_id[i];
                self->heard_op[nh] = self->dir_op[i];
            }
            for (int i = 0; i < nrel; i++) {
                if (self->rel_rid[i] == (int)k) continue;
                self->heard_id[nh] = self->rel_rid[i];
                self->heard_op[nh] = self->rel_op[i];
                nh++;
            }
        }
        int diss = dmvd_step(dm, &self->dp, mt, colour, self->heard_id, self->heard_op, nh);
        if (diss < 0) { PyErr_NoMemory(); return -1; }
        self->kind[k] = diss ? PL_DISS : PL_MEMBER;
        self->op[k] = dm->opinion;
        self->bout[k] = dm->bouts;
        role = self->role_dm;
    } else {
        relay_update(self, k, ndir, nrel);
        const Entry *table = self->table + k * tcap;
        const Py_ssize_t base = k * tcap;
        for (int i = 0; i < c->ntable; i++) {
            self->pay_rid[base + i] = table[i].rid;
            self->pay_op[base + i] = table[i].op;
            self->pay_age[base + i] = table[i].stamp + c->now;
        }
        self->npay[k] = c->ntable;
        self->kind[k] = PL_RELAY;
        role = self->role_relay;
    }
    if (walk_step(&self->walk[k], &self->wp, mt, in->rows[k], hypot_below_py,
                  &self->wheels[2 * k]) < 0) return -1;
    return role;
}

/* step(tick, codes, prox, near, down, a, b, d, rng) -> (wheels bytes, reported
 * list): SwarmBank.step's interface (swarm.c) */
static PyObject *dist_step(DistributedBank *self, PyObject *args) {
    Py_ssize_t n = self->n;
    StepIn in;
    PyObject *reported = NULL, *result = NULL;
    if (step_in_parse(&in, args, n) < 0) goto done;
    if (radio_deliver(&self->radio, in.tick, self->range, self->period, self->drop, in.rng) < 0)
        goto done;
    reported = PyList_New(n);
    if (reported == NULL) goto done;
    g_hypot = self->hypot;
    for (Py_ssize_t k = 0; k < n; k++) {
        self->sending[k] = 0;
        self->kind[k] = PL_NONE;
        if (in.dn[k]) {
            self->wheels[2 * k] = self->wheels[2 * k + 1] = 0.0;   /* frozen: not read */
            Py_INCREF(Py_None);
            PyList_SET_ITEM(reported, k, Py_None);
            continue;
        }
        int role = dist_step_one(self, k, &in);
        if (role < 0) goto done;
        self->sending[k] = 1;        /* every payload has "m": never None or {} */
        const Dist *c = &self->dist[k];
        Py_INCREF(Py_None);
        PyObject *t = make_telemetry(self->telemetry, self->dmvd[k].opinion, role, c->s,
                                     PyFloat_FromDouble(c->alpha), Py_None);
        if (t == NULL) goto done;
        PyList_SET_ITEM(reported, k, t);
    }
    if (radio_send(&self->radio, in.tick, in.a.v.buf, in.b.v.buf, in.d.v.buf, in.npairs, in.dn,
                   self->sending) < 0) goto done;
    /* this tick's payloads are what the next tick hears */
#define SWAP(T, x, y) do { T t_ = self->x; self->x = self->y; self->y = t_; } while (0)
    SWAP(uint8_t *, kind, last_kind);
    SWAP(int *, op, last_op);
    SWAP(long *, bout, last_bout);
    SWAP(int *, npay, last_npay);
    SWAP(int *, pay_rid, last_pay_rid);
    SWAP(int *, pay_op, last_pay_op);
    SWAP(long *, pay_age, last_pay_age);
#undef SWAP
    result = step_result(self->wheels, n, reported);
done:
    Py_XDECREF(reported);
    step_in_release(&in);
    return result;
}

static PyObject *dist_sent(DistributedBank *self, PyObject *args) {
    (void)args;
    return radio_sent(&self->radio);
}

static PyMethodDef dist_methods[] = {
    {"step", (PyCFunction)dist_step, METH_VARARGS, "One tick of every robot."},
    {"load", (PyCFunction)dist_load, METH_VARARGS, "Robot k's state from its controller."},
    {"store", (PyCFunction)dist_store, METH_VARARGS, "Robot k's state into its controller."},
    {"sent", (PyCFunction)dist_sent, METH_NOARGS, "Who broadcast at the last tick (bytes, 1 a robot)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject DistributedBankType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "subcdm.world._native.DistributedBank",
    .tp_basicsize = sizeof(DistributedBank),
    .tp_dealloc = (destructor)dist_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Every robot of a distributed run (agent/controllers/distributed.py) in C.",
    .tp_methods = dist_methods,
    .tp_init = (initproc)dist_init,
    .tp_new = PyType_GenericNew,
};

int subcdm_add_distributed(PyObject *m) {
    /* native_tick.py refuses a larger relay_slots (the Python path) by this */
    if (PyModule_AddIntConstant(m, "DISTRIBUTED_RELAY_CAP", RELAY_CAP) < 0) return -1;
    return add_type(m, &DistributedBankType, "DistributedBank");
}
