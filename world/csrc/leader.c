/* The leader controllers (agent/controllers/leader.py: LeaderController with
 * LeaderEvaluation) of every robot of a run in one object, bit for bit, and
 * the radio between them: the same branches, the same draws in the same
 * order, the same IEEE operations, the same broadcasts (which keys, and
 * whether a robot sends at all) and the same Telemetry.
 *
 * Built like SwarmBank (swarm.c) from the run's Python controllers (their
 * state and stream imported; construction and its draws stay Python), with
 * ``load(k, ctrl)`` for a respawn and ``store(k, ctrl)`` putting every field
 * back. Payloads are C structs here: what a robot hears at tick t is what
 * its neighbours sent at t - 1 (a double buffer).
 *
 * Python semantics mirrored (each also noted where it is used):
 * - None-able ints (leader_id, hop, candidate, last_tick, hold_opinion,
 *   final) are a flag or -1 next to the value;
 * - ``beat`` starts as a float (election_timeout + 1) with election =
 *   "start": it is a double here with its Python type beside it, so float
 *   arithmetic is float arithmetic and store gives back the same type;
 *   timeout, election_timeout and settle are the controller's own values (a
 *   float, or an int if the config gave ints), compared as doubles: exact for
 *   the int operands (< 2^53) the other side always is;
 * - dicts (the evaluation's opinions) keep insertion order; an update of a
 *   key keeps its place;
 * - the route tuple (h + 1, a + 1, s) compares lexicographically.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#include "common.h"
#include "parts.h"

/* -- the state ----------------------------------------------------------- */

/* LeaderParams, and the controller's derived values (robot 0's: the run's) */
typedef struct {
    double role_mean_ticks;     /* role_mean_s * tick_rate */
    double timeout;             /* the controller's timeout (hop_timeout_s * tick_rate) */
    double live;                /* election_timeout */
    double settle;              /* settle */
    long leader_hop, max_hops, n_op, k, max_opinions, s_max, fixed_s;
    double r_op;
    double tau_op_ticks;        /* tau_op_s * tick_rate */
    double s_limit_ticks;       /* s_time_limit_s * tick_rate */
    int cwd;                    /* collect_while_disseminating */
    int elections;              /* election != "off" */
    long tick_rate;
} LeaderP;

enum { EV_INCONSISTENT = 0, EV_TIME_LIMIT = 1, EV_FINAL = 2 };

typedef struct {
    int kind;
    long value;
} Event;

/* LeaderEvaluation */
typedef struct {
    long s;
    int nops, capops;           /* opinions: rid -> op, insertion order (a dict) */
    int *op_id, *op_op;
    long hold;
    int hold_op;                /* -1: None */
    long since_s;
    Py_ssize_t ndec, capdec;
    signed char *dec;           /* decisions (0/1) */
    int final;                  /* -1: None */
    Py_ssize_t nev, capev;
    Event *ev;                  /* events, never cleared (as in Python) */
} Eval;

typedef struct {
    long id;
    int has_leader; long leader_id;
    int has_hop; long hop;
    long age, s;
    int member;
    long role_remaining;
    int is_leader;
    int has_ev;
    Eval ev;
    double beat; int beat_float;
    int has_cand; long cand, cand_age, cand_since;
    long now;
    int has_last; long last_tick;
} Leader;

/* one robot's broadcast: which keys are there, and their values */
typedef struct {
    uint8_t has_L, has_h, has_E, diss;
    long L, b, s, h, a, e_id, e_age;
    int o;
} Payload;

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    MT *mt;
    Walk *walk;
    Dmvd *dmvd;
    Leader *ld;
    WalkP wp;
    DmvdP dp;
    LeaderP lp;
    PyObject *lp_obj;            /* robot 0's LeaderParams: every controller's must equal it */
    Radio radio;
    double range, drop;
    long period;
    int role_dm, role_idle, role_leader;
    PyTypeObject *telemetry;
    PyObject *hypot;
    PyObject *eval_cls;          /* LeaderEvaluation, for a robot that became leader in C */
    PyObject *ev_names[3];       /* "inconsistent", "time-limit", "final" */
    /* this tick's broadcasts, then the last tick's (what the radio delivers) */
    uint8_t *sending, *last_sending;
    Payload *pay, *last_pay;
    int *nb_id, *nb_op;          /* one robot's heard list, scratch */
    double *wheels;
} LeaderBank;

static const char *EV_NAMES[3] = {"inconsistent", "time-limit", "final"};

/* -- LeaderEvaluation ------------------------------------------------------ */

static void eval_reset(Eval *e, const LeaderP *p) {
    e->s = p->fixed_s ? p->fixed_s : 1;     /* p.fixed_s or 1 */
    e->nops = 0;
    e->hold = 0;
    e->hold_op = -1;
    e->since_s = 0;
    e->ndec = 0;
    e->final = -1;
    e->nev = 0;
}

static void eval_free(Eval *e) {
    free(e->op_id); free(e->op_op); free(e->dec); free(e->ev);
    memset(e, 0, sizeof(*e));
}

static int eval_event(Eval *e, int kind, long value) {
    if (e->nev == e->capev) {
        Py_ssize_t cap = e->capev ? 2 * e->capev : 8;
        Event *ne = realloc(e->ev, cap * sizeof(Event));
        if (ne == NULL) return -1;
        e->ev = ne;
        e->capev = cap;
    }
    e->ev[e->nev].kind = kind;
    e->ev[e->nev].value = value;
    e->nev++;
    return 0;
}

static int eval_decision(Eval *e, int d) {
    if (e->ndec == e->capdec) {
        Py_ssize_t cap = e->capdec ? 2 * e->capdec : 8;
        signed char *nd = realloc(e->dec, cap);
        if (nd == NULL) return -1;
        e->dec = nd;
        e->capdec = cap;
    }
    e->dec[e->ndec++] = (signed char)d;
    return 0;
}

/* opinions[rid] = op: an existing key keeps its place (dict order) */
static int eval_put(Eval *e, int rid, int op) {
    for (int i = 0; i < e->nops; i++) {
        if (e->op_id[i] == rid) { e->op_op[i] = op; return 0; }
    }
    if (e->nops == e->capops) {
        int cap = e->capops ? 2 * e->capops : 32;
        int *ni = realloc(e->op_id, cap * sizeof(int));
        if (ni == NULL) return -1;
        e->op_id = ni;
        int *no = realloc(e->op_op, cap * sizeof(int));
        if (no == NULL) return -1;
        e->op_op = no;
        e->capops = cap;
    }
    e->op_id[e->nops] = rid;
    e->op_op[e->nops] = op;
    e->nops++;
    return 0;
}

static int eval_has(const Eval *e, int rid) {
    for (int i = 0; i < e->nops; i++) if (e->op_id[i] == rid) return 1;
    return 0;
}

static int eval_raise(Eval *e, const LeaderP *p, int reason) {
    if (e->s < p->s_max) e->s += 1;
    e->nops = 0;
    e->hold = 0;
    e->hold_op = -1;
    e->since_s = 0;
    return eval_event(e, reason, e->s);
}

/* LeaderEvaluation.step; ``heard``: n (id, op) pairs. -1: out of memory */
static int eval_step(Eval *e, const LeaderP *p, int own, const int *hid, const int *hop, int n) {
    if (e->final >= 0 || p->fixed_s) return 0;
    e->since_s += 1;
    for (int i = 0; i < n; i++) {
        /* rid in opinions or len(opinions) < max_opinions */
        if (eval_has(e, hid[i]) || e->nops < p->max_opinions) {
            if (eval_put(e, hid[i], hop[i]) < 0) return -1;
        }
    }
    int sd = -1;                               /* step_decision, -1: None */
    if (e->nops >= p->n_op) {
        long white = own, n1 = e->nops + 1;
        for (int i = 0; i < e->nops; i++) white += e->op_op[i];
        long hi = white > n1 - white ? white : n1 - white;   /* max(white, n - white) */
        /* int / int: the correctly rounded quotient, as (double)a / (double)b here */
        double share = (double)hi / (double)n1;
        if (share > p->r_op) sd = white * 2 > n1 ? 1 : 0;
    }
    if (sd >= 0 && sd == e->hold_op) {
        e->hold += 1;
    } else {
        e->hold = sd >= 0 ? 1 : 0;
        e->hold_op = sd;
    }
    if (sd >= 0 && (double)e->hold > p->tau_op_ticks) {
        if (eval_decision(e, sd) < 0) return -1;
        /* last = decisions[-k:]; len(last) == k and all equal: only for k > 0
         * (k <= 0: the slice is never k long) */
        int all = p->k > 0 && e->ndec >= p->k;
        for (Py_ssize_t i = e->ndec - (all ? p->k : 0); all && i < e->ndec; i++) {
            if (e->dec[i] != sd) all = 0;
        }
        if (all) {
            e->final = sd;
            return eval_event(e, EV_FINAL, sd);
        }
        return eval_raise(e, p, EV_INCONSISTENT);
    } else if ((double)e->since_s > p->s_limit_ticks) {
        return eval_raise(e, p, EV_TIME_LIMIT);
    }
    return 0;
}

/* -- LeaderController ------------------------------------------------------ */

static inline int ld_lost(const Leader *L, const LeaderP *p) { return L->beat > p->live; }

static void ld_lead(Leader *L, const LeaderP *p) {
    L->is_leader = 1;
    L->has_leader = 1; L->leader_id = L->id;
    L->has_hop = 1; L->hop = p->leader_hop;
    L->age = 0;
    L->beat = 0.0; L->beat_float = 0;
    L->has_ev = 1;                 /* a new LeaderEvaluation */
    eval_reset(&L->ev, p);
    L->s = L->ev.s;
    L->has_cand = 0;
    L->member = 1;
}

static void ld_follow(Leader *L, long leader, long beat, long s) {
    if (L->is_leader) { L->is_leader = 0; L->has_ev = 0; }
    L->has_leader = 1; L->leader_id = leader;
    L->beat = (double)beat; L->beat_float = 0;
    L->has_hop = 0;
    L->s = s;
    L->has_cand = 0;
}

/* update_leader; ``src``/``ns``: this tick's senders (ascending, the inbox's order) */
static void ld_update_leader(Leader *L, const LeaderP *p, const Payload *last, const int32_t *src,
                             Py_ssize_t ns) {
    if (L->is_leader) {
        L->has_hop = 1; L->hop = p->leader_hop;
        L->age = 0;
        L->beat = 0.0; L->beat_float = 0;
        L->s = L->ev.s;
    } else {
        L->beat += 1.0;            /* an int stays an int (exact), a float adds as a float */
        L->age += 1;
    }
    const double live = p->live, timeout = p->timeout;
    int has_leader = L->has_leader, is_leader = L->is_leader;
    long leader_id = L->leader_id;
    int has_best = 0;
    long b0 = 0, b1 = 0, b2 = 0;
    for (Py_ssize_t q = 0; q < ns; q++) {
        const Payload *pl = &last[src[q]];
        if (!pl->has_L) continue;
        long leader = pl->L, beat = pl->b + 1;
        if (!has_leader || leader != leader_id) {          /* leader != leader_id (None too) */
            if ((double)beat > live) continue;
            if (is_leader) {
                if (leader < L->id) continue;
            } else if (!(!has_leader || ld_lost(L, p) || leader > leader_id)) {
                continue;
            }
            ld_follow(L, leader, beat, pl->s);
            has_leader = L->has_leader; leader_id = L->leader_id; is_leader = L->is_leader;
            has_best = 0;
        } else if ((double)beat < L->beat) {
            L->beat = (double)beat; L->beat_float = 0;
        }
        if (is_leader) continue;
        if (!pl->has_h) continue;
        long a = pl->a;
        if ((double)a >= timeout) continue;
        long r0 = pl->h + 1, r1 = a + 1, r2 = pl->s;
        /* route < best: tuple order */
        if (!has_best || r0 < b0 || (r0 == b0 && (r1 < b1 || (r1 == b1 && r2 < b2)))) {
            has_best = 1; b0 = r0; b1 = r1; b2 = r2;
        }
    }
    if (L->is_leader) return;
    if (has_best && b0 <= p->max_hops) {
        long s;
        if (!L->has_hop || b0 < L->hop || (double)L->age > timeout) {
            L->has_hop = 1; L->hop = b0; L->age = b1; s = b2;
        } else if (b0 == L->hop && b1 <= L->age) {
            L->age = b1; s = b2;
        } else {
            s = L->s;
        }
        if (!p->fixed_s) L->s = s;
    }
    if (L->has_hop && (double)L->age > timeout) L->has_hop = 0;
}

static void ld_update_election(Leader *L, const LeaderP *p, const Payload *last,
                               const int32_t *src, Py_ssize_t ns) {
    if (L->is_leader || !p->elections) return;
    if (!ld_lost(L, p)) { L->has_cand = 0; return; }
    if (L->has_cand) L->cand_age += 1;
    for (Py_ssize_t q = 0; q < ns; q++) {
        const Payload *pl = &last[src[q]];
        if (!pl->has_E) continue;
        long cand = pl->e_id, age = pl->e_age + 1;
        if (!L->has_cand || cand > L->cand || (cand == L->cand && age < L->cand_age)) {
            if (!L->has_cand || cand != L->cand) L->cand_since = L->now;   /* None != cand */
            L->has_cand = 1; L->cand = cand; L->cand_age = age;
        }
    }
    if (L->has_cand && (double)L->cand_age > p->settle) L->has_cand = 0;
    if (!L->has_cand || L->cand < L->id) {
        L->has_cand = 1; L->cand = L->id; L->cand_age = 0; L->cand_since = L->now;
    } else if (L->cand == L->id) {
        L->cand_age = 0;
        if ((double)(L->now - L->cand_since) >= p->settle) ld_lead(L, p);
    }
}

static void ld_resume(Leader *L, long missed) {
    L->now += missed;
    L->beat += (double)missed;
    L->age += missed;
    if (L->has_cand) L->cand_age += missed;
}

/* -- Python <-> C ---------------------------------------------------------- */

/* an int or None attribute */
static int get_opt_long(PyObject *o, const char *name, int *has, long *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    if (v == Py_None) {
        *has = 0;
        *out = 0;
        Py_DECREF(v);
        return 0;
    }
    *has = 1;
    *out = PyLong_AsLong(v);
    Py_DECREF(v);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

static PyObject *opt_long(int has, long v) {
    if (!has) Py_RETURN_NONE;
    return PyLong_FromLong(v);
}

static int eval_load(Eval *e, PyObject *ev) {
    int has;
    long v;
    if (get_long(ev, "s", &e->s) < 0 || get_long(ev, "hold", &e->hold) < 0
        || get_long(ev, "since_s", &e->since_s) < 0) return -1;
    if (get_opt_long(ev, "hold_opinion", &has, &v) < 0) return -1;
    e->hold_op = has ? (int)v : -1;
    if (get_opt_long(ev, "final", &has, &v) < 0) return -1;
    e->final = has ? (int)v : -1;
    PyObject *ops = PyObject_GetAttrString(ev, "opinions");
    if (ops == NULL) return -1;
    int bad = !PyDict_Check(ops);
    e->nops = 0;
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    while (!bad && PyDict_Next(ops, &pos, &key, &value)) {
        bad = eval_put(e, (int)PyLong_AsLong(key), (int)PyLong_AsLong(value)) < 0;
    }
    Py_DECREF(ops);
    PyObject *dec = PyObject_GetAttrString(ev, "decisions");
    if (dec == NULL) return -1;
    e->ndec = 0;
    if (!PyList_Check(dec)) bad = 1;
    for (Py_ssize_t i = 0; !bad && i < PyList_GET_SIZE(dec); i++) {
        bad = eval_decision(e, (int)PyLong_AsLong(PyList_GET_ITEM(dec, i))) < 0;
    }
    Py_DECREF(dec);
    PyObject *evs = PyObject_GetAttrString(ev, "events");
    if (evs == NULL) return -1;
    e->nev = 0;
    if (!PyList_Check(evs)) bad = 1;
    for (Py_ssize_t i = 0; !bad && i < PyList_GET_SIZE(evs); i++) {
        PyObject *t = PyList_GET_ITEM(evs, i);
        PyObject *kind = PyTuple_Check(t) && PyTuple_GET_SIZE(t) == 2 ? PyTuple_GET_ITEM(t, 0) : NULL;
        int kc = -1;
        for (int j = 0; kind && PyUnicode_Check(kind) && j < 3; j++) {
            if (PyUnicode_CompareWithASCIIString(kind, EV_NAMES[j]) == 0) kc = j;
        }
        if (kc < 0) { bad = 1; break; }
        bad = eval_event(e, kc, PyLong_AsLong(PyTuple_GET_ITEM(t, 1))) < 0;
    }
    Py_DECREF(evs);
    if (bad && !PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "unexpected LeaderEvaluation state");
    return (bad || PyErr_Occurred()) ? -1 : 0;
}

static int eval_store(const LeaderBank *self, const Eval *e, PyObject *ev) {
    if (set_long(ev, "s", e->s) < 0 || set_long(ev, "hold", e->hold) < 0
        || set_long(ev, "since_s", e->since_s) < 0
        || set_obj(ev, "hold_opinion", opt_long(e->hold_op >= 0, e->hold_op)) < 0
        || set_obj(ev, "final", opt_long(e->final >= 0, e->final)) < 0) return -1;
    PyObject *ops = PyDict_New();
    if (ops == NULL) return -1;
    for (int i = 0; i < e->nops; i++) {
        PyObject *k = PyLong_FromLong(e->op_id[i]), *v = PyLong_FromLong(e->op_op[i]);
        int r = (k && v) ? PyDict_SetItem(ops, k, v) : -1;
        Py_XDECREF(k);
        Py_XDECREF(v);
        if (r < 0) { Py_DECREF(ops); return -1; }
    }
    if (set_obj(ev, "opinions", ops) < 0) return -1;
    PyObject *dec = PyList_New(e->ndec);
    if (dec == NULL) return -1;
    for (Py_ssize_t i = 0; i < e->ndec; i++) PyList_SET_ITEM(dec, i, PyLong_FromLong(e->dec[i]));
    if (set_obj(ev, "decisions", dec) < 0) return -1;
    PyObject *evs = PyList_New(e->nev);
    if (evs == NULL) return -1;
    for (Py_ssize_t i = 0; i < e->nev; i++) {
        PyList_SET_ITEM(evs, i, Py_BuildValue("(Ol)", self->ev_names[e->ev[i].kind], e->ev[i].value));
    }
    return set_obj(ev, "events", evs);
}

/* an int attribute within +-2^31 (the C side's counts and ids), else the
 * bank refuses the run (NotImplementedError: the Python path steps it) */
static int get_small(PyObject *o, const char *name, long *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    int overflow = 0;
    long long x = PyLong_AsLongLongAndOverflow(v, &overflow);
    Py_DECREF(v);
    if (x == -1 && PyErr_Occurred()) return -1;
    if (overflow || x > 2147483647LL || x < -2147483647LL) {
        PyErr_Format(PyExc_NotImplementedError, "[leader] %s out of the compiled range", name);
        return -1;
    }
    *out = (long)x;
    return 0;
}

/* a float (or int) attribute that is finite and below 1e15: the compiled
 * tick's ranges (exp_ticks' round() into a C long), else NotImplementedError */
static int get_finite(PyObject *o, const char *name, double *out) {
    if (get_double(o, name, out) < 0) return -1;
    if (!isfinite(*out) || fabs(*out) > 1e15) {
        PyErr_Format(PyExc_NotImplementedError, "%s = %g is outside the compiled range", name, *out);
        return -1;
    }
    return 0;
}

static int leaderp_load(LeaderP *lp, PyObject *ctrl, PyObject *p) {
    double role_mean_s, tau_op_s, s_limit_s;
    if (get_long(ctrl, "tick_rate", &lp->tick_rate) < 0
        || get_finite(p, "role_mean_s", &role_mean_s) < 0
        || get_finite(ctrl, "timeout", &lp->timeout) < 0
        || get_finite(ctrl, "election_timeout", &lp->live) < 0
        || get_finite(ctrl, "settle", &lp->settle) < 0
        || get_small(p, "leader_hop", &lp->leader_hop) < 0
        || get_small(p, "max_hops", &lp->max_hops) < 0
        || get_small(p, "n_op", &lp->n_op) < 0
        || get_small(p, "k", &lp->k) < 0
        || get_small(p, "max_opinions", &lp->max_opinions) < 0
        || get_small(p, "s_max", &lp->s_max) < 0
        || get_small(p, "fixed_s", &lp->fixed_s) < 0
        || get_double(p, "r_op", &lp->r_op) < 0
        || get_finite(p, "tau_op_s", &tau_op_s) < 0
        || get_finite(p, "s_time_limit_s", &s_limit_s) < 0
        || get_bool(p, "collect_while_disseminating", &lp->cwd) < 0
        || get_bool(ctrl, "elections", &lp->elections) < 0) return -1;
    double rate = (double)lp->tick_rate;
    /* float * int in Python: the int as a double (exact), one multiply; an
     * int * int product is exact either way */
    lp->role_mean_ticks = role_mean_s * rate;
    lp->tau_op_ticks = tau_op_s * rate;
    lp->s_limit_ticks = s_limit_s * rate;
    if (fabs(lp->role_mean_ticks) > 1e15) {
        PyErr_SetString(PyExc_NotImplementedError, "role_mean_s is outside the compiled range");
        return -1;
    }
    return 0;
}

static int leader_load_one(LeaderBank *self, Py_ssize_t k, PyObject *ctrl) {
    PyObject *rng = NULL, *walk = NULL, *dmvd = NULL, *lp = NULL, *ev = NULL, *beat = NULL;
    int r = -1;
    Leader *L = &self->ld[k];
    if (get_sub(ctrl, "rng", &rng) < 0 || get_sub(ctrl, "walk", &walk) < 0
        || get_sub(ctrl, "dmvd", &dmvd) < 0 || get_sub(ctrl, "lp", &lp) < 0) goto done;
    PyObject *wrng = PyObject_GetAttrString(walk, "rng"), *drng = PyObject_GetAttrString(dmvd, "rng");
    int same = wrng == rng && drng == rng;
    Py_XDECREF(wrng);
    Py_XDECREF(drng);
    if (!same) {
        PyErr_SetString(PyExc_ValueError, "walk and DMVD must draw from the controller's stream");
        goto done;
    }
    if (lp != self->lp_obj) {      /* the run's [leader] serves every robot */
        int eq = PyObject_RichCompareBool(lp, self->lp_obj, Py_EQ);
        if (eq < 0) goto done;
        if (!eq) {
            PyErr_SetString(PyExc_NotImplementedError, "robots with different [leader] params");
            goto done;
        }
    }
    if (mt_load(&self->mt[k], rng) < 0 || walk_load(&self->walk[k], walk) < 0
        || dmvd_load(&self->dmvd[k], dmvd) < 0) goto done;
    if (get_small(ctrl, "id", &L->id) < 0
        || get_opt_long(ctrl, "leader_id", &L->has_leader, &L->leader_id) < 0
        || get_opt_long(ctrl, "hop", &L->has_hop, &L->hop) < 0
        || get_long(ctrl, "age", &L->age) < 0 || get_long(ctrl, "s", &L->s) < 0
        || get_bool(ctrl, "member", &L->member) < 0
        || get_long(ctrl, "role_remaining", &L->role_remaining) < 0
        || get_bool(ctrl, "is_leader", &L->is_leader) < 0
        || get_opt_long(ctrl, "candidate", &L->has_cand, &L->cand) < 0
        || get_long(ctrl, "candidate_age", &L->cand_age) < 0
        || get_long(ctrl, "candidate_since", &L->cand_since) < 0
        || get_long(ctrl, "now", &L->now) < 0
        || get_opt_long(ctrl, "last_tick", &L->has_last, &L->last_tick) < 0
        || get_sub(ctrl, "beat", &beat) < 0 || get_sub(ctrl, "evaluation", &ev) < 0) goto done;
    /* beat: an int, or the float election_timeout + 1 (election = "start") */
    L->beat_float = PyFloat_Check(beat);
    L->beat = PyFloat_AsDouble(beat);
    if (PyErr_Occurred()) goto done;
    L->has_ev = ev != Py_None;
    if (L->has_ev && eval_load(&L->ev, ev) < 0) goto done;
    r = 0;
done:
    Py_XDECREF(rng); Py_XDECREF(walk); Py_XDECREF(dmvd); Py_XDECREF(lp);
    Py_XDECREF(ev); Py_XDECREF(beat);
    return r;
}

static void leader_dealloc(LeaderBank *self) {
    for (Py_ssize_t k = 0; self->dmvd && k < self->n; k++) {
        free(self->dmvd[k].heard_id);
        free(self->dmvd[k].heard_op);
    }
    for (Py_ssize_t k = 0; self->ld && k < self->n; k++) eval_free(&self->ld[k].ev);
    free(self->mt); free(self->walk); free(self->dmvd); free(self->ld);
    free(self->sending); free(self->last_sending); free(self->pay); free(self->last_pay);
    free(self->nb_id); free(self->nb_op); free(self->wheels);
    radio_free(&self->radio);
    Py_XDECREF(self->telemetry);
    Py_XDECREF(self->hypot);
    Py_XDECREF(self->eval_cls);
    Py_XDECREF(self->lp_obj);
    for (int i = 0; i < 3; i++) Py_XDECREF(self->ev_names[i]);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* LeaderBank(controllers, cos, sin, telemetry, role_dm, comm_range, drop,
 *            period, hypot, role_idle, role_leader, evaluation): the first
 * nine as SwarmBank's; NotImplementedError for a run it does not step. */
static int leader_init(LeaderBank *self, PyObject *args, PyObject *kw) {
    static char *names[] = {"controllers", "cos", "sin", "telemetry", "role_dm", "comm_range",
                            "drop", "period", "hypot", "role_idle", "role_leader", "evaluation",
                            NULL};
    PyObject *ctrls, *cos, *sin, *tel, *hyp, *evc;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O!O!O!O!iddlOiiO", names, &PyList_Type, &ctrls,
                                     &PyTuple_Type, &cos, &PyTuple_Type, &sin, &PyType_Type, &tel,
                                     &self->role_dm, &self->range, &self->drop, &self->period,
                                     &hyp, &self->role_idle, &self->role_leader, &evc))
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
    Py_INCREF(evc);
    self->eval_cls = evc;
    for (int i = 0; i < 3; i++) {
        self->ev_names[i] = PyUnicode_InternFromString(EV_NAMES[i]);
        if (self->ev_names[i] == NULL) return -1;
    }
    Py_ssize_t nn = n ? n : 1;
    self->mt = calloc(nn, sizeof(MT));
    self->walk = calloc(nn, sizeof(Walk));
    self->dmvd = calloc(nn, sizeof(Dmvd));
    self->ld = calloc(nn, sizeof(Leader));
    self->sending = calloc(nn, 1);
    self->last_sending = calloc(nn, 1);
    self->pay = calloc(nn, sizeof(Payload));
    self->last_pay = calloc(nn, sizeof(Payload));
    self->nb_id = calloc(nn, sizeof(int));
    self->nb_op = calloc(nn, sizeof(int));
    self->wheels = calloc(2 * nn, sizeof(double));
    if (!self->mt || !self->walk || !self->dmvd || !self->ld || !self->sending
        || !self->last_sending || !self->pay || !self->last_pay || !self->nb_id || !self->nb_op
        || !self->wheels) {
        PyErr_NoMemory();
        return -1;
    }
    if (radio_init(&self->radio, n) < 0) return -1;
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *c = PyList_GET_ITEM(ctrls, k);
        if (k == 0) {    /* the parameters are the run's: robot 0's serve all */
            PyObject *walk = NULL, *dmvd = NULL;
            int bad = get_sub(c, "walk", &walk) < 0 || get_sub(c, "dmvd", &dmvd) < 0
                      || walkp_load(&self->wp, walk, cos, sin) < 0 || dmvdp_load(&self->dp, dmvd) < 0
                      || get_sub(c, "lp", &self->lp_obj) < 0
                      || leaderp_load(&self->lp, c, self->lp_obj) < 0;
            Py_XDECREF(walk);
            Py_XDECREF(dmvd);
            if (bad) return -1;
        }
        if (leader_load_one(self, k, c) < 0) return -1;
        if (self->ld[k].id != k) {
            PyErr_SetString(PyExc_NotImplementedError, "robot ids are not 0..n-1");
            return -1;
        }
    }
    return 0;
}

static PyObject *leader_load(LeaderBank *self, PyObject *args) {
    Py_ssize_t k;
    PyObject *ctrl;
    if (!PyArg_ParseTuple(args, "nO", &k, &ctrl)) return NULL;
    if (k < 0 || k >= self->n) return PyErr_Format(PyExc_IndexError, "robot %zd", k);
    if (leader_load_one(self, k, ctrl) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *leader_store(LeaderBank *self, PyObject *args) {
    Py_ssize_t k;
    PyObject *ctrl;
    if (!PyArg_ParseTuple(args, "nO", &k, &ctrl)) return NULL;
    if (k < 0 || k >= self->n) return PyErr_Format(PyExc_IndexError, "robot %zd", k);
    const Leader *L = &self->ld[k];
    PyObject *rng = NULL, *walk = NULL, *dmvd = NULL, *ev = NULL, *res = NULL;
    if (get_sub(ctrl, "rng", &rng) < 0 || get_sub(ctrl, "walk", &walk) < 0
        || get_sub(ctrl, "dmvd", &dmvd) < 0) goto done;
    if (mt_store(&self->mt[k], rng) < 0 || walk_store(&self->walk[k], walk) < 0
        || dmvd_store(&self->dmvd[k], dmvd) < 0) goto done;
    if (set_obj(ctrl, "leader_id", opt_long(L->has_leader, L->leader_id)) < 0
        || set_obj(ctrl, "hop", opt_long(L->has_hop, L->hop)) < 0
        || set_long(ctrl, "age", L->age) < 0 || set_long(ctrl, "s", L->s) < 0
        || set_obj(ctrl, "member", PyBool_FromLong(L->member)) < 0
        || set_long(ctrl, "role_remaining", L->role_remaining) < 0
        || set_obj(ctrl, "is_leader", PyBool_FromLong(L->is_leader)) < 0
        || set_obj(ctrl, "beat", L->beat_float ? PyFloat_FromDouble(L->beat)
                                               : PyLong_FromDouble(L->beat)) < 0
        || set_obj(ctrl, "candidate", opt_long(L->has_cand, L->cand)) < 0
        || set_long(ctrl, "candidate_age", L->cand_age) < 0
        || set_long(ctrl, "candidate_since", L->cand_since) < 0
        || set_long(ctrl, "now", L->now) < 0
        || set_obj(ctrl, "last_tick", opt_long(L->has_last, L->last_tick)) < 0) goto done;
    if (!L->has_ev) {
        if (PyObject_SetAttrString(ctrl, "evaluation", Py_None) < 0) goto done;
    } else {
        if (get_sub(ctrl, "evaluation", &ev) < 0) goto done;
        if (ev == Py_None) {       /* it became leader in C: lead() makes a new one */
            Py_DECREF(ev);
            ev = PyObject_CallFunction(self->eval_cls, "Ol", self->lp_obj, self->lp.tick_rate);
            if (ev == NULL || PyObject_SetAttrString(ctrl, "evaluation", ev) < 0) goto done;
        }
        if (eval_store(self, &L->ev, ev) < 0) goto done;
    }
    res = Py_None;
    Py_INCREF(res);
done:
    Py_XDECREF(rng); Py_XDECREF(walk); Py_XDECREF(dmvd); Py_XDECREF(ev);
    return res;
}

/* step(tick, codes, prox, near, down, a, b, d, rng) -> (wheels bytes, reported
 * list): SwarmBank.step's interface. */
static PyObject *leader_step(LeaderBank *self, PyObject *args) {
    Py_ssize_t n = self->n;
    StepIn in;
    PyObject *reported = NULL, *result = NULL;
    if (step_in_parse(&in, args, n) < 0) goto done;
    if (radio_deliver(&self->radio, in.tick, self->range, self->period, self->drop, in.rng) < 0)
        goto done;
    reported = PyList_New(n);
    if (reported == NULL) goto done;
    const Radio *r = &self->radio;
    const LeaderP *lp = &self->lp;
    const Payload *last = self->last_pay;
    g_hypot = self->hypot;
    for (Py_ssize_t k = 0; k < n; k++) {
        self->sending[k] = 0;
        if (in.dn[k]) {
            self->wheels[2 * k] = self->wheels[2 * k + 1] = 0.0;   /* frozen: not read */
            Py_INCREF(Py_None);
            PyList_SET_ITEM(reported, k, Py_None);
            continue;
        }
        MT *mt = &self->mt[k];
        Dmvd *dm = &self->dmvd[k];
        Leader *L = &self->ld[k];
        const int32_t *src = r->src + r->start[k];
        Py_ssize_t ns = r->start[k + 1] - r->start[k];
        long tick = in.tick;
        if (L->has_last && tick > L->last_tick + 1 && !L->is_leader)
            ld_resume(L, tick - L->last_tick - 1);
        L->has_last = 1; L->last_tick = tick;
        L->now += 1;
        ld_update_leader(L, lp, last, src, ns);
        ld_update_election(L, lp, last, src, ns);
        L->role_remaining -= 1;
        if (L->role_remaining <= 0) {
            L->role_remaining = exp_ticks(mt, lp->role_mean_ticks);
            int was = L->member;
            L->member = L->is_leader || (L->has_hop && L->hop <= L->s);
            if (L->member && !was) dmvd_start(dm, &self->dp, mt);
        }
        int diss = 0;
        if (L->member) {
            /* heard = disseminated(inbox) if the evaluation or DMVD listens */
            int nh = 0;
            if (L->has_ev || dm->state == DISSEMINATE) {
                for (Py_ssize_t q = 0; q < ns; q++) {
                    const Payload *pl = &last[src[q]];
                    if (!pl->diss) continue;
                    self->nb_id[nh] = src[q];
                    self->nb_op[nh] = pl->o;
                    nh++;
                }
            }
            /* read before this tick's DMVD step */
            int collecting = !lp->cwd || dm->state == DISSEMINATE;
            int colour = ground_colour((int)in.code[k], mt);
            diss = dmvd_step(dm, &self->dp, mt, colour, self->nb_id, self->nb_op, nh);
            if (diss < 0) { PyErr_NoMemory(); goto done; }
            if (L->has_ev) {
                if (eval_step(&L->ev, lp, dm->opinion, self->nb_id, self->nb_op,
                              collecting ? nh : 0) < 0) { PyErr_NoMemory(); goto done; }
                L->s = L->ev.s;
            }
        }
        if (walk_step(&self->walk[k], &self->wp, mt, in.rows[k], hypot_below_py,
                      &self->wheels[2 * k]) < 0) goto done;
        int op = dm->opinion;
        Payload *pl = &self->pay[k];
        memset(pl, 0, sizeof(*pl));
        if (L->has_leader && !ld_lost(L, lp)) {
            /* beat is an int whenever leader_id is set (lead, follow and the
             * heartbeat set it from ints; only "start" begins with a float,
             * with no leader) */
            pl->has_L = 1; pl->L = L->leader_id; pl->b = (long)L->beat; pl->s = L->s;
            if (L->has_hop) {
                pl->has_h = 1;
                pl->h = L->is_leader ? 0 : L->hop;
                pl->a = L->age;
            }
        }
        if (L->has_cand) { pl->has_E = 1; pl->e_id = L->cand; pl->e_age = L->cand_age; }
        if (diss) { pl->diss = 1; pl->o = op; }
        /* ``broadcast or None``: an empty payload sends nothing */
        self->sending[k] = pl->has_L || pl->has_E || pl->diss;
        int role = L->is_leader ? self->role_leader : (L->member ? self->role_dm : self->role_idle);
        PyObject *final;
        if (L->has_ev && L->ev.final >= 0) final = PyLong_FromLong(L->ev.final);
        else { final = Py_None; Py_INCREF(final); }
        Py_INCREF(Py_None);
        PyObject *t = make_telemetry(self->telemetry, op, role, L->s, Py_None, final);
        if (t == NULL) goto done;
        PyList_SET_ITEM(reported, k, t);
    }
    if (radio_send(&self->radio, in.tick, in.a.v.buf, in.b.v.buf, in.d.v.buf, in.npairs, in.dn,
                   self->sending) < 0) goto done;
    /* this tick's broadcasts are what the next tick hears */
    uint8_t *ts = self->last_sending; self->last_sending = self->sending; self->sending = ts;
    Payload *tp = self->last_pay; self->last_pay = self->pay; self->pay = tp;
    result = step_result(self->wheels, n, reported);
done:
    Py_XDECREF(reported);
    step_in_release(&in);
    return result;
}

static PyObject *leader_sent(LeaderBank *self, PyObject *args) {
    (void)args;
    return radio_sent(&self->radio);
}

static PyMethodDef leader_methods[] = {
    {"step", (PyCFunction)leader_step, METH_VARARGS, "One tick of every robot."},
    {"load", (PyCFunction)leader_load, METH_VARARGS, "Robot k's state from its controller."},
    {"store", (PyCFunction)leader_store, METH_VARARGS, "Robot k's state into its controller."},
    {"sent", (PyCFunction)leader_sent, METH_NOARGS, "Who broadcast at the last tick (bytes, 1 a robot)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject LeaderBankType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "subcdm.world._native.LeaderBank",
    .tp_basicsize = sizeof(LeaderBank),
    .tp_dealloc = (destructor)leader_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Every robot of a leader-based run (agent/controllers/leader.py) in C.",
    .tp_methods = leader_methods,
    .tp_init = (initproc)leader_init,
    .tp_new = PyType_GenericNew,
};

int subcdm_add_leader(PyObject *m) {
    return add_type(m, &LeaderBankType, "LeaderBank");
}
