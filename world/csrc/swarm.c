/* The whole-swarm DMVD controllers (agent/controllers/swarm.py), every robot
 * of a run in one object, bit for bit, and the radio between them.
 *
 * A bank is built from the run's Python controllers: it takes each robot's
 * state and random stream (getstate) from them, steps every robot of a tick
 * in one call, and puts the state back (``store``), so a test can compare
 * every field with the pure-Python path's. orchestrator/running/native_tick.py
 * decides which runs use it: only the built-in classes; plugins stay Python.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#include "common.h"
#include "parts.h"

/* -- the swarm bank ------------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    Py_ssize_t n;
    MT *mt;
    Walk *walk;
    Dmvd *dmvd;
    WalkP wp;
    DmvdP dp;
    Radio radio;
    double range, drop;
    long period;
    int role_dm;
    PyTypeObject *telemetry;     /* subcdm.core.messages.Telemetry */
    PyObject *hypot;             /* math.hypot */
    /* this tick's broadcasts, then the last tick's (what the radio delivers) */
    uint8_t *sending, *last_sending;
    int *op, *last_op;
    int *nb_id, *nb_op;          /* one robot's heard list, scratch */
    double *wheels;
} SwarmBank;

static void swarm_dealloc(SwarmBank *self) {
    if (self->dmvd) {
        for (Py_ssize_t k = 0; k < self->n; k++) {
            free(self->dmvd[k].heard_id);
            free(self->dmvd[k].heard_op);
        }
    }
    free(self->mt); free(self->walk); free(self->dmvd);
    free(self->sending); free(self->last_sending); free(self->op); free(self->last_op);
    free(self->nb_id); free(self->nb_op); free(self->wheels);
    radio_free(&self->radio);
    Py_XDECREF(self->telemetry);
    Py_XDECREF(self->hypot);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* robot k's state from its Python SwarmController */
static int swarm_load_one(SwarmBank *self, Py_ssize_t k, PyObject *ctrl) {
    PyObject *rng = NULL, *walk = NULL, *dmvd = NULL;
    int r = -1;
    if (get_sub(ctrl, "rng", &rng) < 0 || get_sub(ctrl, "walk", &walk) < 0
        || get_sub(ctrl, "dmvd", &dmvd) < 0) goto done;
    PyObject *wrng = PyObject_GetAttrString(walk, "rng"), *drng = PyObject_GetAttrString(dmvd, "rng");
    int same = wrng == rng && drng == rng;
    Py_XDECREF(wrng);
    Py_XDECREF(drng);
    if (!same) {
        PyErr_SetString(PyExc_ValueError, "walk and DMVD must draw from the controller's stream");
        goto done;
    }
    if (mt_load(&self->mt[k], rng) < 0 || walk_load(&self->walk[k], walk) < 0
        || dmvd_load(&self->dmvd[k], dmvd) < 0) goto done;
    r = 0;
done:
    Py_XDECREF(rng);
    Py_XDECREF(walk);
    Py_XDECREF(dmvd);
    return r;
}

static int swarm_init(SwarmBank *self, PyObject *args, PyObject *kw) {
    static char *names[] = {"controllers", "cos", "sin", "telemetry", "role_dm", "comm_range",
                            "drop", "period", "hypot", NULL};
    PyObject *ctrls, *cos, *sin, *tel, *hyp;
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O!O!O!O!iddlO", names, &PyList_Type, &ctrls,
                                     &PyTuple_Type, &cos, &PyTuple_Type, &sin, &PyType_Type, &tel,
                                     &self->role_dm, &self->range, &self->drop, &self->period, &hyp))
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
    Py_ssize_t nn = n ? n : 1;
    self->mt = calloc(nn, sizeof(MT));
    self->walk = calloc(nn, sizeof(Walk));
    self->dmvd = calloc(nn, sizeof(Dmvd));
    self->sending = calloc(nn, 1);
    self->last_sending = calloc(nn, 1);
    self->op = calloc(nn, sizeof(int));
    self->last_op = calloc(nn, sizeof(int));
    self->nb_id = calloc(nn, sizeof(int));
    self->nb_op = calloc(nn, sizeof(int));
    self->wheels = calloc(2 * nn, sizeof(double));
    if (!self->mt || !self->walk || !self->dmvd || !self->sending || !self->last_sending
        || !self->op || !self->last_op || !self->nb_id || !self->nb_op || !self->wheels) {
        PyErr_NoMemory();
        return -1;
    }
    if (radio_init(&self->radio, n) < 0) return -1;
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *c = PyList_GET_ITEM(ctrls, k);
        if (k == 0) {    /* the parameters are the run's: robot 0's serve all */
            PyObject *walk = NULL, *dmvd = NULL;
            int bad = get_sub(c, "walk", &walk) < 0 || get_sub(c, "dmvd", &dmvd) < 0
                      || walkp_load(&self->wp, walk, cos, sin) < 0 || dmvdp_load(&self->dp, dmvd) < 0;
            Py_XDECREF(walk);
            Py_XDECREF(dmvd);
            if (bad) return -1;
        }
        if (swarm_load_one(self, k, c) < 0) return -1;
    }
    return 0;
}

static PyObject *swarm_load(SwarmBank *self, PyObject *args) {
    Py_ssize_t k;
    PyObject *ctrl;
    if (!PyArg_ParseTuple(args, "nO", &k, &ctrl)) return NULL;
    if (k < 0 || k >= self->n) return PyErr_Format(PyExc_IndexError, "robot %zd", k);
    if (swarm_load_one(self, k, ctrl) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *swarm_store(SwarmBank *self, PyObject *args) {
    Py_ssize_t k;
    PyObject *ctrl;
    if (!PyArg_ParseTuple(args, "nO", &k, &ctrl)) return NULL;
    if (k < 0 || k >= self->n) return PyErr_Format(PyExc_IndexError, "robot %zd", k);
    PyObject *rng = NULL, *walk = NULL, *dmvd = NULL;
    PyObject *res = NULL;
    if (get_sub(ctrl, "rng", &rng) < 0 || get_sub(ctrl, "walk", &walk) < 0
        || get_sub(ctrl, "dmvd", &dmvd) < 0) goto done;
    if (mt_store(&self->mt[k], rng) < 0 || walk_store(&self->walk[k], walk) < 0
        || dmvd_store(&self->dmvd[k], dmvd) < 0) goto done;
    res = Py_None;
    Py_INCREF(res);
done:
    Py_XDECREF(rng);
    Py_XDECREF(walk);
    Py_XDECREF(dmvd);
    return res;
}

/* step(tick, codes int64[n], prox float64[n*24], near int64[m], down uint8[n],
 *      a int64[p], b int64[p], d float64[p], rng) -> (wheels bytes, reported list)
 * ``near``: the robots whose proximity rows may see something (the others'
 * are not read); a, b, d: the World's neighbour pairs at this tick (for the
 * radio's delivery at the next); rng: the range gate's stream. */
static PyObject *swarm_step(SwarmBank *self, PyObject *args) {
    Py_ssize_t n = self->n;
    StepIn in;
    PyObject *reported = NULL, *result = NULL;
    if (step_in_parse(&in, args, n) < 0) goto done;
    if (radio_deliver(&self->radio, in.tick, self->range, self->period, self->drop, in.rng) < 0)
        goto done;
    reported = PyList_New(n);
    if (reported == NULL) goto done;
    const Radio *r = &self->radio;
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
        int colour = ground_colour((int)in.code[k], mt);
        int nh = 0;
        if (dm->state == DISSEMINATE) {   /* DMVD listens only while disseminating */
            for (Py_ssize_t q = r->start[k]; q < r->start[k + 1]; q++) {
                int s = r->src[q];
                self->nb_id[nh] = s;
                self->nb_op[nh] = self->last_op[s];
                nh++;
            }
        }
        int diss = dmvd_step(dm, &self->dp, mt, colour, self->nb_id, self->nb_op, nh);
        if (diss < 0) { PyErr_NoMemory(); goto done; }
        if (walk_step(&self->walk[k], &self->wp, mt, in.rows[k], hypot_below_py,
                      &self->wheels[2 * k]) < 0) goto done;
        self->sending[k] = (uint8_t)diss;
        self->op[k] = dm->opinion;
        Py_INCREF(Py_None);
        Py_INCREF(Py_None);
        PyObject *t = make_telemetry(self->telemetry, dm->opinion, self->role_dm, 0, Py_None,
                                     Py_None);
        if (t == NULL) goto done;
        PyList_SET_ITEM(reported, k, t);
    }
    if (radio_send(&self->radio, in.tick, in.a.v.buf, in.b.v.buf, in.d.v.buf, in.npairs, in.dn,
                   self->sending) < 0) goto done;
    /* this tick's broadcasts are what the next tick hears */
    uint8_t *ts = self->last_sending; self->last_sending = self->sending; self->sending = ts;
    int *to = self->last_op; self->last_op = self->op; self->op = to;
    result = step_result(self->wheels, n, reported);
done:
    Py_XDECREF(reported);
    step_in_release(&in);
    return result;
}

static PyObject *swarm_sent(SwarmBank *self, PyObject *args) {
    (void)args;
    return radio_sent(&self->radio);
}

static PyMethodDef swarm_methods[] = {
    {"step", (PyCFunction)swarm_step, METH_VARARGS, "One tick of every robot."},
    {"load", (PyCFunction)swarm_load, METH_VARARGS, "Robot k's state from its controller."},
    {"store", (PyCFunction)swarm_store, METH_VARARGS, "Robot k's state into its controller."},
    {"sent", (PyCFunction)swarm_sent, METH_NOARGS, "Who broadcast at the last tick (bytes, 1 a robot)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject SwarmBankType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "subcdm.world._native.SwarmBank",
    .tp_basicsize = sizeof(SwarmBank),
    .tp_dealloc = (destructor)swarm_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Every robot of a whole-swarm DMVD run (agent/controllers/swarm.py) in C.",
    .tp_methods = swarm_methods,
    .tp_init = (initproc)swarm_init,
    .tp_new = PyType_GenericNew,
};

int subcdm_add_swarm(PyObject *m) {
    return add_type(m, &SwarmBankType, "SwarmBank");
}
