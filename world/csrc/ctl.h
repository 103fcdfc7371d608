/* The shared building blocks of the built-in controllers in C, step for step
 * agent/controllers/walk.py (RandomWalk) and agent/controllers/dmvd.py (Dmvd,
 * ground_colour): the same branches, the same draws in the same order, the
 * same IEEE operations. Plain C: bank.c moves state in and out of the Python
 * objects. */
#ifndef SUBCDM_CTL_H
#define SUBCDM_CTL_H

#include <math.h>
#include <stdlib.h>

#include "mt.h"

#define PROX 24

/* walk.py */
enum { STRAIGHT = 0, ROTATE = 1 };
enum { NO_TURN = 0, SOFT_TURN = 1, HARD_TURN = 2 };

typedef struct {
    double v;              /* p.max_speed (_v) */
    double hard, soft, none, cone;   /* radians, as RandomWalk computed them */
    double avoid_length;
    double rotate_max_ticks;         /* p.rotate_max_s * tick_rate */
    double straight_mean_ticks;      /* p.straight_mean_s * tick_rate */
    double cos[PROX], sin[PROX];     /* walk.py's _COS, _SIN */
} WalkP;

typedef struct {
    int state, turn, direction;
    long remaining;
} Walk;

/* CPython's math.hypot is not libm's (it is correctly rounded by its own
 * algorithm): where the one comparison that uses it could go either way, the
 * caller asks Python's. Returns -1 for "ask", else 0/1 for hypot(sx, sy) < limit. */
static inline int hypot_below_clear(double sx, double sy, double limit) {
    double h = hypot(sx, sy);
    if (fabs(h - limit) <= 1e-12 * limit) return -1;
    return h < limit;
}

static inline void walk_go_straight(Walk *w, const WalkP *p, MT *mt) {
    w->state = STRAIGHT;
    w->remaining = exp_ticks(mt, p->straight_mean_ticks);
}

/* RandomWalk.wheels_towards */
static inline void walk_towards(Walk *w, const WalkP *p, double angle, double out[2]) {
    double a = fabs(angle);
    if (w->turn == HARD_TURN && a <= p->soft) {
        w->turn = SOFT_TURN;
    } else if (w->turn == SOFT_TURN) {
        if (a > p->hard) w->turn = HARD_TURN;
        else if (a <= p->none) w->turn = NO_TURN;
    } else if (w->turn == NO_TURN) {
        if (a > p->hard) w->turn = HARD_TURN;
        else if (a > p->none) w->turn = SOFT_TURN;
    }
    double v = p->v, slow, fast;
    if (w->turn == NO_TURN) {
        slow = fast = v;
    } else if (w->turn == SOFT_TURN) {
        double factor = (p->hard - a) / p->hard;
        slow = v * factor;
        fast = v * (2.0 - factor);
        if (v < fast) fast = v;            /* min(fast, v) */
    } else {
        slow = -v;
        fast = v;
    }
    if (angle > 0) { out[0] = slow; out[1] = fast; }
    else { out[0] = fast; out[1] = slow; }
}

/* RandomWalk.step. ``prox`` NULL: nothing near. ``hypot_below(sx, sy)`` is
 * Python's math.hypot(sx, sy) < avoid_length, for the rare close call (see
 * hypot_below_clear); returns -1 on a Python error. 0 ok, -1 error. */
typedef int (*HypotBelow)(double sx, double sy, double limit);

static inline int walk_step(Walk *w, const WalkP *p, MT *mt, const double *prox, HypotBelow hb,
                     double out[2]) {
    double v = p->v;
    w->remaining -= 1;
    if (w->state == ROTATE) {
        if (w->remaining <= 0) walk_go_straight(w, p, mt);
        out[0] = -v * (double)w->direction;
        out[1] = v * (double)w->direction;
        return 0;
    }
    if (w->remaining <= 0) {
        long rot = (long)mt_uniform(mt, 0.0, p->rotate_max_ticks);   /* int(): toward 0 */
        w->direction = mt_random(mt) < 0.5 ? 1 : -1;
        if (rot > 0) { w->state = ROTATE; w->remaining = rot; }
        else walk_go_straight(w, p, mt);
    }
    int any = 0;
    if (prox != NULL) {
        for (int i = 0; i < PROX; i++) if (prox[i] != 0.0) { any = 1; break; }
    }
    if (!any) {
        w->turn = NO_TURN;
        out[0] = out[1] = v;
        return 0;
    }
    /* only the rays that see something, in order, from +0.0 (as compress() does) */
    double sx = 0.0, sy = 0.0;
    for (int i = 0; i < PROX; i++) {
        double r = prox[i];
        if (r != 0.0) { sx += r * p->cos[i]; sy += r * p->sin[i]; }
    }
    double angle = atan2(sy, sx);
    if (fabs(angle) <= p->cone) {
        int below = hypot_below_clear(sx, sy, p->avoid_length);
        if (below < 0) below = hb(sx, sy, p->avoid_length);
        if (below < 0) return -1;
        if (below) {
            w->turn = NO_TURN;
            out[0] = out[1] = v;
            return 0;
        }
    }
    walk_towards(w, p, atan2(-sy, -sx), out);
    return 0;
}

/* dmvd.py */
enum { EXPLORE = 0, DISSEMINATE = 1 };

typedef struct {
    double explore_mean_ticks;      /* p.explore_mean_s * tick_rate */
    double g_s;                     /* p.dissemination_g_s */
    double tick_rate;
    int quality_floor, majority, two;
} DmvdP;

typedef struct {
    int opinion, state, bouts;
    long remaining, t_o, t_e;
    double quality;
    /* heard: id -> latest opinion, in first-heard order (a dict) */
    int nheard, capheard;
    int *heard_id, *heard_op;
    /* last_two: the last two distinct neighbours heard, latest last */
    int ntwo;
    int two_id[2], two_op[2];
} Dmvd;

/* ground_colour from the 4 readings' code (8 w0 + 4 w1 + 2 w2 + w3, w = 1 white) */
static inline int ground_colour(int code, MT *mt) {
    int white = ((code >> 3) & 1) + ((code >> 2) & 1) + ((code >> 1) & 1) + (code & 1);
    int black = 4 - white;
    if (black > 2) return 0;
    if (black < 2) return 1;
    return mt_random(mt) < 0.5 ? 0 : 1;
}

static inline void dmvd_start(Dmvd *d, const DmvdP *p, MT *mt) {
    d->state = EXPLORE;
    d->remaining = exp_ticks(mt, p->explore_mean_ticks);
    d->t_o = d->t_e = 0;
}

static inline int dmvd_hear(Dmvd *d, int id, int op) {
    for (int i = 0; i < d->nheard; i++) {
        if (d->heard_id[i] == id) { d->heard_op[i] = op; return 0; }
    }
    if (d->nheard == d->capheard) {
        int cap = d->capheard ? 2 * d->capheard : 16;
        int *ni = realloc(d->heard_id, sizeof(int) * cap);
        if (ni == NULL) return -1;
        d->heard_id = ni;
        int *no = realloc(d->heard_op, sizeof(int) * cap);
        if (no == NULL) return -1;
        d->heard_op = no;
        d->capheard = cap;
    }
    d->heard_id[d->nheard] = id;
    d->heard_op[d->nheard] = op;
    d->nheard++;
    return 0;
}

static inline void dmvd_hear_two(Dmvd *d, int id, int op) {
    int ids[3], ops[3], n = 0;
    for (int i = 0; i < d->ntwo; i++) {
        if (d->two_id[i] != id) { ids[n] = d->two_id[i]; ops[n] = d->two_op[i]; n++; }
    }
    ids[n] = id; ops[n] = op; n++;
    int from = n > 2 ? n - 2 : 0;
    d->ntwo = n - from;
    for (int i = 0; i < d->ntwo; i++) { d->two_id[i] = ids[from + i]; d->two_op[i] = ops[from + i]; }
}

static inline int cmp_int(const void *a, const void *b) {
    int x = *(const int *)a, y = *(const int *)b;
    return (x > y) - (x < y);
}

static inline int dmvd_vote(Dmvd *d, const DmvdP *p, MT *mt) {
    if (p->majority) {
        int white = d->opinion;
        for (int i = 0; i < d->nheard; i++) white += d->heard_op[i];
        int black = d->nheard + 1 - white;
        if (white != black) d->opinion = white > black ? 1 : 0;
        else d->opinion = mt_random(mt) < 0.5 ? 0 : 1;
    } else if (p->two) {
        if (d->ntwo == 2) {
            long choice = mt_below(mt, 3);
            if (choice < 2) d->opinion = d->two_op[choice];
        } else if (d->ntwo == 1 && d->two_op[0] != d->opinion) {
            if (mt_random(mt) < 0.5) d->opinion = d->two_op[0];
        }
    } else if (d->nheard) {
        /* sorted(heard)[randrange(len)], then that id's opinion */
        int *ids = malloc(sizeof(int) * d->nheard);
        if (ids == NULL) return -1;
        for (int i = 0; i < d->nheard; i++) ids[i] = d->heard_id[i];
        qsort(ids, d->nheard, sizeof(int), cmp_int);
        int pick = ids[mt_below(mt, d->nheard)];
        free(ids);
        for (int i = 0; i < d->nheard; i++) {
            if (d->heard_id[i] == pick) { d->opinion = d->heard_op[i]; break; }
        }
    }
    return 0;
}

/* Dmvd.step: returns 1 if it disseminates now, 0 if not, -1 out of memory.
 * ``nb_id``/``nb_op``: the n disseminating neighbours heard this tick. */
static inline int dmvd_step(Dmvd *d, const DmvdP *p, MT *mt, int colour, const int *nb_id,
                     const int *nb_op, int n) {
    d->remaining -= 1;
    if (d->state == EXPLORE) {
        d->t_e += 1;
        if (colour == d->opinion) d->t_o += 1;
        if (d->remaining <= 0) {
            long t_o = d->t_o, t_e = d->t_e;
            if (p->quality_floor) { if (t_o < 1) t_o = 1; if (t_e < 1) t_e = 1; }
            d->quality = (double)t_o / (double)t_e;
            d->state = DISSEMINATE;
            d->bouts += 1;
            d->remaining = exp_ticks(mt, d->quality * p->g_s * p->tick_rate);
            d->nheard = 0;
            d->ntwo = 0;
            return 1;
        }
        return 0;
    }
    if (p->two) {
        for (int i = 0; i < n; i++) dmvd_hear_two(d, nb_id[i], nb_op[i]);
    } else {
        for (int i = 0; i < n; i++) if (dmvd_hear(d, nb_id[i], nb_op[i]) < 0) return -1;
    }
    if (d->remaining <= 0) {
        if (dmvd_vote(d, p, mt) < 0) return -1;
        dmvd_start(d, p, mt);
        return 0;
    }
    return 1;
}

#endif
