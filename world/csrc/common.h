/* What every bank shares (common.c). */
#ifndef SUBCDM_COMMON_H
#define SUBCDM_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>

#include "ctl.h"

/* What was sent at one tick, and the deliveries it makes at the next:
 * route() of world/rangegate.py for payloads held here. */
typedef struct {
    Py_ssize_t n;
    long tick;              /* the tick sent at; -2: nothing */
    Py_ssize_t npairs, cappairs;
    int64_t *a, *b;         /* the World's neighbour pairs at that tick ... */
    double *d;              /* ... and their distances */
    uint8_t *muted;         /* down at that tick: neither sends nor listens */
    uint8_t *sending;
    /* deliveries: CSR by receiver, each receiver's senders ascending */
    Py_ssize_t *start;      /* n + 1 */
    int32_t *src;
    Py_ssize_t capdel;
    int32_t *tmp_src, *tmp_dst;
    Py_ssize_t *count;
} Radio;

typedef struct {
    Py_buffer v;
    int held;
} Buf;

/* one tick's input: step(tick, codes int64[n], prox float64[n*24], near int64[m],
 * down uint8[n], a int64[p], b int64[p], d float64[p], rng) */
typedef struct {
    long tick;
    PyObject *rng;          /* the range gate's stream (borrowed) */
    Buf codes, prox, nearb, down, a, b, d;
    Py_ssize_t npairs;
    const int64_t *code;    /* ground code per robot, after the noise */
    const uint8_t *dn;      /* 1: down this tick */
    const double **rows;    /* proximity row per robot, NULL: nothing near */
} StepIn;

extern PyObject *g_hypot;   /* math.hypot, for hypot_below_py */

int get_long(PyObject *o, const char *name, long *out);
int get_int(PyObject *o, const char *name, int *out);
int get_double(PyObject *o, const char *name, double *out);
int get_bool(PyObject *o, const char *name, int *out);
int get_sub(PyObject *o, const char *name, PyObject **out);
int set_obj(PyObject *o, const char *name, PyObject *v);
int set_long(PyObject *o, const char *name, long v);
int mt_load(MT *mt, PyObject *rng);
int mt_store(const MT *mt, PyObject *rng);
int walkp_load(WalkP *p, PyObject *walk, PyObject *cos, PyObject *sin);
int walk_load(Walk *w, PyObject *walk);
int walk_store(const Walk *w, PyObject *walk);
int dmvdp_load(DmvdP *p, PyObject *dmvd);
int dmvd_load(Dmvd *d, PyObject *dmvd);
int dmvd_store(const Dmvd *d, PyObject *dmvd);
int radio_init(Radio *r, Py_ssize_t n);
void radio_free(Radio *r);
int radio_send(Radio *r, long tick, const int64_t *a, const int64_t *b, const double *d, Py_ssize_t npairs, const uint8_t *down, const uint8_t *sending);
void bucket_sort(Py_ssize_t n, const int32_t *major, const int32_t *minor, Py_ssize_t m, Py_ssize_t *count, Py_ssize_t *start, int32_t *out_minor);
int radio_deliver(Radio *r, long tick, double range, long period, double drop, PyObject *rng);
int buf_get(Buf *b, PyObject *o, Py_ssize_t itemsize, Py_ssize_t count, const char *what, int writable);
void buf_release(Buf *b);
int step_in_parse(StepIn *in, PyObject *args, Py_ssize_t n);
void step_in_release(StepIn *in);
PyObject *make_telemetry(PyTypeObject *type, int op, int role, long s, PyObject *alpha, PyObject *final);
int hypot_below_py(double sx, double sy, double limit);
PyObject *radio_sent(const Radio *r);
PyObject *step_result(const double *wheels, Py_ssize_t n, PyObject *reported);
int add_type(PyObject *m, PyTypeObject *type, const char *name);

#endif
