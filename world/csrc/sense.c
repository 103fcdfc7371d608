/* Sensing, neighbour pairs and the radio (world/sensors.py, world/spatial.py,
 * world/rangegate.py), bit for bit: the plain C functions of sense.h, then
 * their Python bindings (subcdm_sense_methods). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "parts.h"
#include "sense.h"

#define NPROX SUBCDM_PROXIMITY_COUNT

/* libm throughout, as numpy calls it here (np.sin, np.cos, np.arctan2, np.hypot
 * equal libm's bit for bit on this platform). GCC turns a cos and a sin of one
 * angle into glibc's sincos, which gives the same bits as the two calls (the
 * same code inside; 0 mismatches in 2e7 values, and tests/test_native_sense.py). */

/* core/params.py's GROUND_OFFSETS (body frame, m) */
static const double GROUND_OX[4] = {0.063, -0.063, -0.063, 0.063};
static const double GROUND_OY[4] = {0.0116, 0.0116, -0.0116, -0.0116};
/* sensors.py's _WALL_SLACK */
#define WALL_SLACK 1e-6

/* core/params.py's PROXIMITY_ANGLES: math.radians(7.5 + 15.0 k), which CPython
 * computes as x * (pi / 180.0) */
static double proximity_angle(int k) { return (7.5 + 15.0 * k) * (M_PI / 180.0); }

/* np.minimum / np.maximum: a NaN on either side gives NaN */
static double np_min(double a, double b) { return (a <= b || isnan(a)) ? a : b; }
static double np_max(double a, double b) { return (a >= b || isnan(a)) ? a : b; }

/* numpy's float remainder: fmod, then the divisor added when the signs differ;
 * a zero result takes the divisor's sign */
static double np_remainder(double a, double b) {
    /* fmod(a, b) is a itself when |a| < |b| (C11 7.12.10.1: a - n b, |result| < |b|) */
    double mod = fabs(a) < fabs(b) ? a : fmod(a, b);
    if (b == 0.0) return mod;
    if (mod != 0.0) {
        if ((b < 0) != (mod < 0)) mod += b;
    } else {
        mod = copysign(0.0, b);
    }
    return mod;
}

/* ------------------------------------------------------------ neighbour pairs */

void subcdm_pairs_free(subcdm_pairs *p) {
    free(p->a); free(p->b); free(p->d);
    p->a = p->b = NULL; p->d = NULL;
    p->len = p->cap = 0;
}

static int pairs_push(subcdm_pairs *p, int64_t i, int64_t j, double d) {
    if (p->len == p->cap) {
        size_t cap = p->cap ? 2 * p->cap : 256;
        int64_t *a = realloc(p->a, cap * sizeof *a);
        if (a == NULL) return -1;
        p->a = a;
        int64_t *b = realloc(p->b, cap * sizeof *b);
        if (b == NULL) return -1;
        p->b = b;
        double *dd = realloc(p->d, cap * sizeof *dd);
        if (dd == NULL) return -1;
        p->d = dd;
        p->cap = cap;
    }
    p->a[p->len] = i < j ? i : j;
    p->b[p->len] = i < j ? j : i;
    p->d[p->len] = d;
    p->len++;
    return 0;
}

/* The grid cell of coordinate v along one axis: clamped, so rounding (or a
 * non-finite point, which pairs with nothing) cannot leave the table. */
static size_t cell_of(double v, double lo, double cell, size_t cells) {
    double c = floor((v - lo) / cell);
    if (!(c >= 0.0)) return 0;
    if (c >= (double)(cells - 1)) return cells - 1;
    return (size_t)c;
}

int subcdm_pairs_within(const double *pts, size_t stride, size_t n, double radius,
                        subcdm_pairs *out) {
    out->len = 0;
    if (n < 2 || !(radius >= 0.0)) return 0;
    double x0 = INFINITY, x1 = -INFINITY, y0 = INFINITY, y1 = -INFINITY;
    for (size_t i = 0; i < n; i++) {
        double x = pts[i * stride], y = pts[i * stride + 1];
        if (!isfinite(x) || !isfinite(y)) continue;
        if (x < x0) x0 = x;
        if (x > x1) x1 = x;
        if (y < y0) y0 = y;
        if (y > y1) y1 = y;
    }
    if (x0 > x1) x0 = x1 = y0 = y1 = 0.0;
    /* Any cell >= radius finds every pair (neighbours are at most one cell
     * apart); the margins cover the rounding of (v - lo) / cell, relative to
     * the radius and to the coordinates' magnitude. Sparse points get coarser
     * cells so the table stays O(n). */
    double mag = fmax(fmax(fabs(x0), fabs(x1)), fmax(fabs(y0), fabs(y1)));
    double cell = radius * (1.0 + 1e-6) + 1e-12 * mag;
    double span = fmax(x1 - x0, y1 - y0);
    double side = floor(sqrt(4.0 * (double)n + 1024.0));
    if (!(cell >= span / side)) cell = span / side;
    if (!(cell > 0.0)) cell = 1.0;          /* radius 0 and all points in one place */
    /* at most side + 1 cells per axis; an infinite span or cell: one cell */
    double fx = (x1 - x0) / cell, fy = (y1 - y0) / cell;
    size_t nx = fx >= 0.0 && fx < side + 1.0 ? (size_t)fx + 1 : 1;
    size_t ny = fy >= 0.0 && fy < side + 1.0 ? (size_t)fy + 1 : 1;
    size_t cells = nx * ny;
    size_t *start = calloc(cells + 1, sizeof *start);
    size_t *cellof = malloc(n * sizeof *cellof);
    size_t *sorted = malloc(n * sizeof *sorted);
    int rc = -1;
    if (start == NULL || cellof == NULL || sorted == NULL) goto done;
    /* counting sort of the points by cell (key ix * ny + iy) */
    for (size_t i = 0; i < n; i++) {
        size_t c = cell_of(pts[i * stride], x0, cell, nx) * ny
                   + cell_of(pts[i * stride + 1], y0, cell, ny);
        cellof[i] = c;
        start[c + 1]++;
    }
    for (size_t c = 0; c < cells; c++) start[c + 1] += start[c];
    {
        size_t *fill = malloc(cells * sizeof *fill);
        if (fill == NULL) goto done;
        memcpy(fill, start, cells * sizeof *fill);
        for (size_t i = 0; i < n; i++) sorted[fill[cellof[i]]++] = i;
        free(fill);
    }
    /* a squared-distance test with a generous margin first (it can only keep
     * extra candidates: hypot(dx, dy) <= r implies dx^2 + dy^2 <= r^2 (1 + 1e-9)
     * in floating point, and a NaN, as hypot(inf, NaN) is inf, is kept), then
     * libm hypot decides, as np.hypot does */
    double r2 = radius * radius * (1.0 + 1e-9);
    for (size_t ix = 0; ix < nx; ix++) {
        for (size_t iy = 0; iy < ny; iy++) {
            size_t c = ix * ny + iy;
            for (size_t p = start[c]; p < start[c + 1]; p++) {
                size_t i = sorted[p];
                double xi = pts[i * stride], yi = pts[i * stride + 1];
                /* the rest of its own cell, then the half-neighbourhood
                 * (1, -1), (1, 0), (1, 1), (0, 1): each unordered pair once */
                for (int h = 0; h < 5; h++) {
                    size_t lo, hi;
                    if (h == 0) {
                        lo = p + 1; hi = start[c + 1];
                    } else {
                        static const int HX[4] = {1, 1, 1, 0}, HY[4] = {-1, 0, 1, 1};
                        size_t jx = ix + HX[h - 1];
                        if (jx >= nx || (HY[h - 1] < 0 && iy == 0)) continue;
                        size_t jy = iy + HY[h - 1];   /* iy - 1 or iy + 1 */
                        if (jy >= ny) continue;
                        size_t cn = jx * ny + jy;
                        lo = start[cn]; hi = start[cn + 1];
                    }
                    for (size_t q = lo; q < hi; q++) {
                        size_t j = sorted[q];
                        double dx = xi - pts[j * stride], dy = yi - pts[j * stride + 1];
                        if (dx * dx + dy * dy > r2) continue;  /* NaN: hypot decides */
                        double d = hypot(dx, dy);
                        if (d <= radius && pairs_push(out, (int64_t)i, (int64_t)j, d) < 0)
                            goto done;
                    }
                }
            }
        }
    }
    rc = 0;
done:
    free(start); free(cellof); free(sorted);
    return rc;
}

/* ------------------------------------------------------------ ground sensors */

/* floor.py's _cell_index: truncation to int64 (as numpy's astype, the same C
 * conversion: x86-64's cvttsd2si, INT64_MIN for NaN or out of range), clamped */
static int64_t tile_of(double v, double tile, int64_t cells) {
    int64_t t = (int64_t)(v / tile);
    if (t < 0) t = 0;
    if (t > cells - 1) t = cells - 1;
    return t;
}

void subcdm_ground_codes(const double *poses, size_t stride, size_t n, const int64_t *white_bits,
                         int64_t cells, double tile, int64_t *codes) {
    for (size_t i = 0; i < n; i++) {
        const double *p = poses + i * stride;
        double c = cos(p[2]), s = sin(p[2]);
        int64_t code = 0;
        for (int k = 0; k < 4; k++) {
            /* _sensor_xy: (p + cs * ox) + sc * (-oy, +oy), in this order */
            double gx = (p[0] + c * GROUND_OX[k]) + s * (-GROUND_OY[k]);
            double gy = (p[1] + s * GROUND_OX[k]) + c * GROUND_OY[k];
            int64_t idx = tile_of(gx, tile, cells) * cells + tile_of(gy, tile, cells);
            code = 2 * code + white_bits[idx];
        }
        codes[i] = code;
    }
}

/* ------------------------------------------------------------ proximity */

/* Most rays of a robot near a wall or another robot see nothing, and the
 * numpy code's value for those is exactly 0.0, what the row starts with. So
 * only the rays inside an angular window that may see the obstacle are
 * evaluated (with the numpy code's exact arithmetic), which spares most of the
 * cos/sin calls. A window is a necessary condition of the exact geometry,
 * widened by a margin (1e-6 rad, 1e-9 relative) many orders above the
 * rounding of the arithmetic that decides a hit; robots far out (|x|, |y| >
 * 1e6 m, |theta| > 64 rad) or with odd parameters get every ray evaluated. */
#define ALL_RAYS ((uint32_t)((1u << NPROX) - 1))
#define ANGLE_MARGIN 1e-6

/* A robot's ray directions cos/sin(theta + angle_k), computed when first used. */
typedef struct {
    double theta, cs[NPROX], sn[NPROX];
    uint32_t have;
} ray_dirs;

static void ray_dir(ray_dirs *r, int k) {
    if (r->have >> k & 1) return;
    double ang = r->theta + proximity_angle(k);
    r->cs[k] = cos(ang);
    r->sn[k] = sin(ang);
    r->have |= 1u << k;
}

/* Whether a window can be trusted for this robot (see above). */
static int can_cull(const double *p) {
    return fabs(p[0]) <= 1e6 && fabs(p[1]) <= 1e6 && fabs(p[2]) <= 64.0;
}

/* The rays whose angle is within ``half`` of ``centre`` (mod 2 pi). */
static uint32_t window(double theta, double centre, double half) {
    if (!(half < M_PI)) return ALL_RAYS;
    if (!(half >= 0.0)) return 0;
    double base = remainder(theta - centre, 2.0 * M_PI);     /* [-pi, pi] */
    uint32_t mask = 0;
    for (int k = 0; k < NPROX; k++) {
        double delta = base + proximity_angle(k);             /* (-pi, 3 pi) */
        if (delta > M_PI) delta -= 2.0 * M_PI;
        if (fabs(delta) <= half) mask |= 1u << k;
    }
    return mask;
}

/* The rays that may reach a wall: ray k sees the wall x = size only if
 * x + L cos(phi) >= size (L = radius + reach), i.e. within acos((size - x) / L)
 * of angle 0; likewise the other three walls. */
static uint32_t wall_rays(const double *p, double radius, double reach, double size) {
    double L = radius + reach;
    if (!can_cull(p) || !(L > 0.0) || !(fabs(size) <= 1e6) || !isfinite(reach)) return ALL_RAYS;
    double eps = 1e-9 * (1.0 + fabs(size) + fabs(p[0]) + fabs(p[1]) + L);
    const double gap[4] = {size - p[0], p[0], size - p[1], p[1]};   /* to each wall */
    const double centre[4] = {0.0, M_PI, M_PI / 2, -M_PI / 2};       /* its direction */
    uint32_t mask = 0;
    for (int w = 0; w < 4; w++) {
        double u = (gap[w] - eps) / L;
        if (u > 1.0) continue;                          /* out of reach */
        if (u <= -1.0) return ALL_RAYS;
        mask |= window(p[2], centre[w], acos(u) + ANGLE_MARGIN);
    }
    return mask;
}

/* The rays of the robot at p that may hit the disc of radius ``radius`` at q,
 * d apart: the ray's line passes within radius of q only if its angle to the
 * direction of q is within asin(radius / d) (and a ray pointing away from q
 * never comes nearer than d). */
static uint32_t robot_rays(const double *p, const double *q, double d, double radius) {
    if (!can_cull(p) || !can_cull(q) || !(d > 0.0) || !(radius / d <= 0.99)) return ALL_RAYS;
    double to_q = atan2(q[1] - p[1], q[0] - p[0]);
    return window(p[2], to_q, asin(radius / d) + ANGLE_MARGIN);
}

/* sensors.py: the rays from the rim against the four walls (assigned) */
static void wall_row(const double *p, ray_dirs *r, uint32_t rays, double radius, double reach,
                     double size, double *row) {
    for (int k = 0; k < NPROX; k++) {
        if (!(rays >> k & 1)) continue;
        ray_dir(r, k);
        double c = r->cs[k], s = r->sn[k];
        double ox = p[0] + radius * c, oy = p[1] + radius * s;
        double tx = INFINITY, ty = INFINITY;
        if (c > 0) tx = (size - ox) / c;
        else if (c < 0) tx = (-ox) / c;
        if (s > 0) ty = (size - oy) / s;
        else if (s < 0) ty = (-oy) / s;
        double t = np_max(np_min(tx, ty), 0.0);
        row[k] = t <= reach ? 1.0 - t / reach : 0.0;
    }
}

/* sensors.py: the rays of src (at p) against the disc of dst (at q), maxed in */
static void robot_row(const double *p, const double *q, ray_dirs *r, uint32_t rays,
                      double radius, double reach, double *row) {
    double r2 = radius * radius;
    for (int k = 0; k < NPROX; k++) {
        if (!(rays >> k & 1)) continue;
        ray_dir(r, k);
        double c = r->cs[k], s = r->sn[k];
        double cx = q[0] - (p[0] + radius * c);
        double cy = q[1] - (p[1] + radius * s);
        double proj = cx * c + cy * s;
        double c2 = cx * cx + cy * cy;
        double disc = proj * proj - (c2 - r2);
        double hit_t = disc >= 0 ? proj - sqrt(disc) : NAN;
        if (c2 <= r2) hit_t = 0.0;      /* starting inside the disc */
        double val = (hit_t >= 0 && hit_t <= reach) ? 1.0 - hit_t / reach : 0.0;
        row[k] = np_max(row[k], val);
    }
}

long subcdm_proximity_near(const double *poses, size_t stride, size_t n, double radius,
                           double reach, double size, const int64_t *a, const int64_t *b,
                           const double *d, size_t m, int64_t *near_idx, double **rows) {
    *rows = NULL;
    if (n == 0) return 0;
    /* slot[i]: robot i's row among the near ones (first: 1 if near at all) */
    int64_t *slot = calloc(n, sizeof *slot);
    unsigned char *walled = calloc(n, 1);
    if (slot == NULL || walled == NULL) { free(slot); free(walled); return -1; }
    double edge = radius + reach + WALL_SLACK;
    double hi = size - edge;
    double near = 2 * radius + reach;
    for (size_t i = 0; i < n; i++) {
        double x = poses[i * stride], y = poses[i * stride + 1];
        if (x < edge || x > hi || y < edge || y > hi) walled[i] = 1, slot[i] = 1;
    }
    for (size_t p = 0; p < m; p++) {
        if (d[p] <= near) slot[a[p]] = slot[b[p]] = 1;
    }
    long k = 0;
    for (size_t i = 0; i < n; i++) {
        if (slot[i]) { near_idx[k] = (int64_t)i; slot[i] = k++; } else slot[i] = -1;
    }
    double *out = NULL;
    ray_dirs *dirs = NULL;
    if (k > 0) {
        out = calloc((size_t)k * NPROX, sizeof *out);
        dirs = malloc((size_t)k * sizeof *dirs);
        if (out == NULL || dirs == NULL) {
            free(out); free(dirs); free(slot); free(walled);
            return -1;
        }
        for (long s = 0; s < k; s++) {
            dirs[s].theta = poses[near_idx[s] * stride + 2];
            dirs[s].have = 0;
        }
        for (long s = 0; s < k; s++) {
            const double *p = poses + near_idx[s] * stride;
            if (walled[near_idx[s]])
                wall_row(p, dirs + s, wall_rays(p, radius, reach, size), radius, reach, size,
                         out + NPROX * s);
        }
        for (size_t e = 0; e < m; e++) {
            if (!(d[e] <= near)) continue;
            const double *p = poses + a[e] * stride, *q = poses + b[e] * stride;
            int64_t sa = slot[a[e]], sb = slot[b[e]];
            robot_row(p, q, dirs + sa, robot_rays(p, q, d[e], radius), radius, reach,
                      out + NPROX * sa);
            robot_row(q, p, dirs + sb, robot_rays(q, p, d[e], radius), radius, reach,
                      out + NPROX * sb);
        }
    }
    free(dirs); free(slot); free(walled);
    *rows = out;
    return k;
}

/* ------------------------------------------------------------ radio */

/* Stable counting sort of deliveries by rank of src (by_dst 0) or dst. */
static void counting_pass(const subcdm_delivery *in, subcdm_delivery *out, size_t k, size_t n,
                          const int64_t *rank, int by_dst, size_t *count) {
    memset(count, 0, (n + 1) * sizeof *count);
    for (size_t e = 0; e < k; e++) {
        int64_t r = by_dst ? in[e].dst : in[e].src;
        count[(rank ? rank[r] : r) + 1]++;
    }
    for (size_t c = 0; c < n; c++) count[c + 1] += count[c];
    for (size_t e = 0; e < k; e++) {
        int64_t r = by_dst ? in[e].dst : in[e].src;
        out[count[rank ? rank[r] : r]++] = in[e];
    }
}

/* Sort by (first, second) rank, in stable counting passes: by the second key
 * then the first, or only the first if already in the second key's order. O(k
 * + n), and the (src, dst) of deliveries are unique. */
static int sort_deliveries(subcdm_delivery *dl, size_t k, size_t n, const int64_t *rank,
                           int receiver_first, int presorted) {
    if (k < 2) return 0;
    subcdm_delivery *tmp = malloc(k * sizeof *tmp);
    size_t *count = malloc((n + 1) * sizeof *count);
    if (tmp == NULL || count == NULL) { free(tmp); free(count); return -1; }
    if (presorted) {
        memcpy(tmp, dl, k * sizeof *tmp);
    } else {
        counting_pass(dl, tmp, k, n, rank, !receiver_first, count);
    }
    counting_pass(tmp, dl, k, n, rank, receiver_first, count);
    free(tmp); free(count);
    return 0;
}

long subcdm_deliveries(const int64_t *a, const int64_t *b, const double *d, size_t m,
                       double range, size_t n, const unsigned char *sending,
                       const unsigned char *listening, const int64_t *rank, int by_sender,
                       subcdm_delivery *out) {
    size_t k = 0;
    for (size_t p = 0; p < m; p++) {
        if (!(d[p] <= range)) continue;
        int64_t i = a[p], j = b[p];
        if (sending[i] && (listening == NULL || listening[j]))
            out[k++] = (subcdm_delivery){i, j, d[p], (int64_t)p};
        if (sending[j] && (listening == NULL || listening[i]))
            out[k++] = (subcdm_delivery){j, i, d[p], (int64_t)p};
    }
    if (by_sender && sort_deliveries(out, k, n, rank, 0, 0) < 0) return -1;
    return (long)k;
}

int subcdm_sort_by_receiver(subcdm_delivery *dl, size_t k, size_t n, const int64_t *rank,
                            int by_sender) {
    return sort_deliveries(dl, k, n, rank, 1, by_sender);
}

double subcdm_bearing(const double *poses, size_t stride, int64_t src, int64_t dst) {
    const double *s = poses + src * stride, *r = poses + dst * stride;
    double b = atan2(s[1] - r[1], s[0] - r[0]) - r[2];
    return np_remainder(b + M_PI, 2.0 * M_PI) - M_PI;
}

/* ============================================================ bindings */

/* A C-contiguous buffer of ``kind`` ('d' float64, 'q' int64, '?' one byte):
 * its item count, and for 2-D ones the row length in *cols (NULL: any shape). */
static int get_buffer(PyObject *obj, Py_buffer *view, char kind, const char *what) {
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    const char *f = view->format ? view->format : "B";
    if (*f == '<' || *f == '=' || *f == '@') f++;
    int ok;
    if (kind == 'd') ok = (*f == 'd') && view->itemsize == 8;
    else if (kind == 'q') ok = (*f == 'q' || *f == 'l' || *f == 'n') && view->itemsize == 8;
    else ok = (*f == '?' || *f == 'b' || *f == 'B') && view->itemsize == 1;
    if (!ok || f[1] != '\0') {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous %s array, got format '%s'",
                     what, kind == 'd' ? "float64" : kind == 'q' ? "int64" : "bool",
                     view->format ? view->format : "B");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* Points as rows of at least ``min_cols`` doubles: count and stride. */
static int get_rows(PyObject *obj, Py_buffer *view, Py_ssize_t min_cols, const char *what,
                    size_t *n, size_t *stride) {
    if (get_buffer(obj, view, 'd', what) < 0) return -1;
    if (view->ndim != 2 || view->shape[1] < min_cols) {
        PyErr_Format(PyExc_ValueError, "%s: expected an (N, >= %zd) array", what, min_cols);
        PyBuffer_Release(view);
        return -1;
    }
    *n = (size_t)view->shape[0];
    *stride = (size_t)view->shape[1];
    return 0;
}

/* The pairs (a, b, d) as three buffers of one length m: -1 if one is not a
 * contiguous array of its dtype, -2 if their contents do not fit. */
typedef struct { Py_buffer a, b, d; size_t m; } pair_views;

static int get_pairs(PyObject *a, PyObject *b, PyObject *d, pair_views *pv, size_t n) {
    if (get_buffer(a, &pv->a, 'q', "pairs a") < 0) return -1;
    if (get_buffer(b, &pv->b, 'q', "pairs b") < 0) { PyBuffer_Release(&pv->a); return -1; }
    if (get_buffer(d, &pv->d, 'd', "pairs d") < 0) {
        PyBuffer_Release(&pv->a); PyBuffer_Release(&pv->b); return -1;
    }
    size_t m = (size_t)(pv->a.len / 8);
    int bad = (size_t)(pv->b.len / 8) != m || (size_t)(pv->d.len / 8) != m;
    const int64_t *ia = pv->a.buf, *ib = pv->b.buf;
    for (size_t p = 0; p < m && !bad; p++)
        bad = ia[p] < 0 || ib[p] < 0 || (size_t)ia[p] >= n || (size_t)ib[p] >= n;
    if (bad) {
        PyErr_SetString(PyExc_ValueError, "pairs: unequal lengths or an index out of range");
        PyBuffer_Release(&pv->a); PyBuffer_Release(&pv->b); PyBuffer_Release(&pv->d);
        return -2;
    }
    pv->m = m;
    return 0;
}

static void release_pairs(pair_views *pv) {
    PyBuffer_Release(&pv->a); PyBuffer_Release(&pv->b); PyBuffer_Release(&pv->d);
}

/* pairs_within(points, radius) -> (a, b, d) as bytes (int64, int64, float64) */
static PyObject *py_pairs_within(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *pts;
    double radius;
    if (!PyArg_ParseTuple(args, "Od", &pts, &radius)) return NULL;
    Py_buffer v;
    size_t n, stride;
    if (get_rows(pts, &v, 2, "points", &n, &stride) < 0) return NULL;
    subcdm_pairs p = {0};
    int rc;
    Py_BEGIN_ALLOW_THREADS
    rc = subcdm_pairs_within(v.buf, stride, n, radius, &p);
    Py_END_ALLOW_THREADS
    PyBuffer_Release(&v);
    if (rc < 0) { subcdm_pairs_free(&p); return PyErr_NoMemory(); }
    /* (y# of a NULL pointer would give None, not b"") */
    PyObject *res = Py_BuildValue("(y#y#y#)", p.len ? (char *)p.a : "", (Py_ssize_t)(p.len * 8),
                                  p.len ? (char *)p.b : "", (Py_ssize_t)(p.len * 8),
                                  p.len ? (char *)p.d : "", (Py_ssize_t)(p.len * 8));
    subcdm_pairs_free(&p);
    return res;
}

/* The floor's white bits as int64, checked against cells. */
static int get_floor(PyObject *bits, Py_buffer *v, long long cells) {
    if (get_buffer(bits, v, 'q', "white bits") < 0) return -1;
    if (cells < 1 || v->len / 8 != (Py_ssize_t)(cells * cells)) {
        PyErr_SetString(PyExc_ValueError, "white bits: expected cells * cells entries");
        PyBuffer_Release(v);
        return -1;
    }
    return 0;
}

/* ground_codes(poses, white_bits, tile, cells) -> bytearray of int64 codes */
static PyObject *py_ground_codes(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *poses, *bits;
    double tile;
    long long cells;
    if (!PyArg_ParseTuple(args, "OOdL", &poses, &bits, &tile, &cells)) return NULL;
    Py_buffer pv, bv;
    size_t n, stride;
    if (get_rows(poses, &pv, 3, "poses", &n, &stride) < 0) return NULL;
    if (get_floor(bits, &bv, cells) < 0) { PyBuffer_Release(&pv); return NULL; }
    PyObject *out = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)(n * 8));
    if (out != NULL)
        subcdm_ground_codes(pv.buf, stride, n, bv.buf, cells, tile,
                            (int64_t *)PyByteArray_AS_STRING(out));
    PyBuffer_Release(&pv); PyBuffer_Release(&bv);
    return out;
}

/* ground_readings(poses, white_bits, tile, cells, patterns, flip) -> list:
 * patterns[code] per robot, code inverted (15 - code) where flip (a bool
 * array, or None) is set: sensors.ground_readings with the noise drawn by
 * the caller. */
static PyObject *py_ground_readings(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *poses, *bits, *patterns, *flip;
    double tile;
    long long cells;
    if (!PyArg_ParseTuple(args, "OOdLO!O", &poses, &bits, &tile, &cells, &PyTuple_Type,
                          &patterns, &flip)) return NULL;
    if (PyTuple_GET_SIZE(patterns) != 16) {
        PyErr_SetString(PyExc_ValueError, "patterns: expected 16");
        return NULL;
    }
    Py_buffer pv, bv, fv;
    size_t n, stride;
    if (get_rows(poses, &pv, 3, "poses", &n, &stride) < 0) return NULL;
    if (get_floor(bits, &bv, cells) < 0) { PyBuffer_Release(&pv); return NULL; }
    const unsigned char *fl = NULL;
    if (flip != Py_None) {
        if (get_buffer(flip, &fv, '?', "flip") < 0) goto fail;
        if ((size_t)fv.len != n) {
            PyErr_SetString(PyExc_ValueError, "flip: expected one per robot");
            PyBuffer_Release(&fv);
            goto fail;
        }
        fl = fv.buf;
    }
    PyObject *out = NULL;
    int64_t *codes = malloc((n ? n : 1) * sizeof *codes);
    if (codes == NULL) PyErr_NoMemory();
    else {
        subcdm_ground_codes(pv.buf, stride, n, bv.buf, cells, tile, codes);
        out = PyList_New((Py_ssize_t)n);
        for (size_t i = 0; out != NULL && i < n; i++) {
            int64_t c = (fl != NULL && fl[i]) ? 15 - codes[i] : codes[i];
            PyObject *t = PyTuple_GET_ITEM(patterns, c);
            Py_INCREF(t);
            PyList_SET_ITEM(out, (Py_ssize_t)i, t);
        }
        free(codes);
    }
    if (fl != NULL) PyBuffer_Release(&fv);
    PyBuffer_Release(&pv); PyBuffer_Release(&bv);
    return out;
fail:
    PyBuffer_Release(&pv); PyBuffer_Release(&bv);
    return NULL;
}

/* Parses (poses, radius, reach, size, a, b, d, ...) and runs
 * subcdm_proximity_near: k, the near indices and their rows. */
typedef struct { size_t n; long k; int64_t *near; double *rows; } near_rows;

static int proximity_of(PyObject *poses, double radius, double reach, double size, PyObject *a,
                        PyObject *b, PyObject *d, near_rows *nr) {
    Py_buffer pv;
    pair_views pairs;
    size_t stride;
    nr->near = NULL; nr->rows = NULL; nr->k = 0;
    if (get_rows(poses, &pv, 3, "poses", &nr->n, &stride) < 0) return -1;
    if (get_pairs(a, b, d, &pairs, nr->n) < 0) { PyBuffer_Release(&pv); return -1; }  /* -1 or -2 */
    nr->near = malloc((nr->n ? nr->n : 1) * sizeof *nr->near);
    if (nr->near != NULL)
        nr->k = subcdm_proximity_near(pv.buf, stride, nr->n, radius, reach, size, pairs.a.buf,
                                      pairs.b.buf, pairs.d.buf, pairs.m, nr->near, &nr->rows);
    release_pairs(&pairs);
    PyBuffer_Release(&pv);
    if (nr->near == NULL || nr->k < 0) {
        free(nr->near); nr->near = NULL;
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* proximity_rows(poses, radius, reach, size, a, b, d) -> (best, near): the
 * (n, 24) float64 readings as a bytearray and the sorted int64 indices of the
 * robots that may see something as bytes (sensors.proximity_rows). */
static PyObject *py_proximity_rows(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *poses, *a, *b, *d;
    double radius, reach, size;
    if (!PyArg_ParseTuple(args, "OdddOOO", &poses, &radius, &reach, &size, &a, &b, &d))
        return NULL;
    near_rows nr;
    if (proximity_of(poses, radius, reach, size, a, b, d, &nr) < 0) return NULL;
    PyObject *best = PyByteArray_FromStringAndSize(NULL, (Py_ssize_t)(nr.n * NPROX * 8));
    if (best != NULL) {
        double *bp = (double *)PyByteArray_AS_STRING(best);
        memset(bp, 0, nr.n * NPROX * 8);
        for (long s = 0; s < nr.k; s++)
            memcpy(bp + NPROX * nr.near[s], nr.rows + NPROX * s, NPROX * 8);
    }
    PyObject *res = best == NULL ? NULL
        : Py_BuildValue("(Ny#)", best, (char *)nr.near, (Py_ssize_t)(nr.k * 8));
    free(nr.near); free(nr.rows);
    return res;
}

/* proximity_lists(poses, radius, reach, size, a, b, d, nothing) -> (rows, near):
 * World._readings' lists: rows[k] is ``nothing`` or robot k's list of 24
 * floats, near the (k, row) tuples of the robots that may see something, in
 * order (the same list objects as in rows). */
static PyObject *py_proximity_lists(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *poses, *a, *b, *d, *nothing;
    double radius, reach, size;
    if (!PyArg_ParseTuple(args, "OdddOOOO", &poses, &radius, &reach, &size, &a, &b, &d,
                          &nothing)) return NULL;
    near_rows nr;
    if (proximity_of(poses, radius, reach, size, a, b, d, &nr) < 0) return NULL;
    PyObject *rows = PyList_New((Py_ssize_t)nr.n), *near = PyList_New(nr.k);
    /* most readings are +0.0 (nothing on that ray) or 1.0 (touching): one
     * object each, as floats are immutable (a new float per reading was most
     * of the cost) */
    PyObject *zero = PyFloat_FromDouble(0.0), *one = PyFloat_FromDouble(1.0);
    if (rows == NULL || near == NULL || zero == NULL || one == NULL) goto fail;
    for (size_t i = 0; i < nr.n; i++) {
        Py_INCREF(nothing);
        PyList_SET_ITEM(rows, (Py_ssize_t)i, nothing);
    }
    for (long s = 0; s < nr.k; s++) {
        PyObject *row = PyList_New(NPROX);
        if (row == NULL) goto fail;
        for (int k = 0; k < NPROX; k++) {
            double x = nr.rows[NPROX * s + k];
            PyObject *v = (x == 0.0 && !signbit(x)) ? zero : x == 1.0 ? one : NULL;
            if (v != NULL) Py_INCREF(v);
            else if ((v = PyFloat_FromDouble(x)) == NULL) { Py_DECREF(row); goto fail; }
            PyList_SET_ITEM(row, k, v);
        }
        PyObject *idx = PyLong_FromLongLong(nr.near[s]);
        if (idx == NULL) { Py_DECREF(row); goto fail; }
        PyObject *pair = PyTuple_Pack(2, idx, row);
        Py_DECREF(idx);
        if (pair == NULL) { Py_DECREF(row); goto fail; }
        PyList_SET_ITEM(near, s, pair);
        PyObject *old = PyList_GET_ITEM(rows, nr.near[s]);
        PyList_SET_ITEM(rows, nr.near[s], row);     /* our reference; the tuple has its own */
        Py_DECREF(old);
    }
    free(nr.near); free(nr.rows);
    Py_DECREF(zero); Py_DECREF(one);
    return Py_BuildValue("(NN)", rows, near);
fail:
    Py_XDECREF(rows); Py_XDECREF(near); Py_XDECREF(zero); Py_XDECREF(one);
    free(nr.near); free(nr.rows);
    return NULL;
}

/* The robots' ids as int64 keys and their ranks (the ids' sorted order);
 * 1 if some id is not an int64 (the caller falls back to Python), -1 on error. */
typedef struct { int64_t key; size_t idx; } keyed;

static int cmp_keyed(const void *p, const void *q) {
    const keyed *x = p, *y = q;
    return (x->key > y->key) - (x->key < y->key);
}

static int id_ranks(PyObject **items, size_t n, int64_t *keys, int64_t *rank) {
    keyed *kd = malloc((n ? n : 1) * sizeof *kd);
    if (kd == NULL) { PyErr_NoMemory(); return -1; }
    for (size_t i = 0; i < n; i++) {
        int overflow = 0;
        long long v = PyLong_Check(items[i]) ? PyLong_AsLongLongAndOverflow(items[i], &overflow)
                                              : (overflow = 1, 0);
        if (overflow || (v == -1 && PyErr_Occurred())) { PyErr_Clear(); free(kd); return 1; }
        keys[i] = v;
        kd[i] = (keyed){v, i};
    }
    qsort(kd, n, sizeof *kd, cmp_keyed);
    for (size_t r = 0; r < n; r++) {
        if (r > 0 && kd[r].key == kd[r - 1].key) { free(kd); return 1; }  /* duplicate ids */
        rank[kd[r].idx] = (int64_t)r;
    }
    free(kd);
    return 0;
}

/* The inbox of each receiver of the (receiver-sorted) deliveries: boxes[r] =
 * list of (sender id, dist, bearing, payload). ids: the id objects (exact
 * ints, so equal to what numpy's tolist gives); payload[i]: robot i's
 * broadcast; dist_of: room for one float object per pair (NULL), as both
 * directions of a pair carry the same distance. */
static int fill_boxes(const subcdm_delivery *dl, size_t k, const double *poses, size_t stride,
                      PyObject **ids, PyObject **payload, PyObject **dist_of, PyObject **boxes) {
    size_t first = 0;
    while (first < k) {
        size_t last = first + 1;
        while (last < k && dl[last].dst == dl[first].dst) last++;
        PyObject *box = PyList_New((Py_ssize_t)(last - first));
        if (box == NULL) return -1;
        boxes[dl[first].dst] = box;
        for (size_t e = first; e < last; e++) {
            int64_t s = dl[e].src;
            PyObject *dist = dist_of[dl[e].pair];
            if (dist == NULL) {
                dist = dist_of[dl[e].pair] = PyFloat_FromDouble(dl[e].dist);
                if (dist == NULL) return -1;
            }
            PyObject *item = PyTuple_New(4);
            PyObject *bearing = PyFloat_FromDouble(subcdm_bearing(poses, stride, s, dl[e].dst));
            if (item == NULL || bearing == NULL) {
                Py_XDECREF(item); Py_XDECREF(bearing);
                return -1;
            }
            Py_INCREF(ids[s]); Py_INCREF(dist); Py_INCREF(payload[s]);
            PyTuple_SET_ITEM(item, 0, ids[s]);
            PyTuple_SET_ITEM(item, 1, dist);
            PyTuple_SET_ITEM(item, 2, bearing);
            PyTuple_SET_ITEM(item, 3, payload[s]);
            PyList_SET_ITEM(box, (Py_ssize_t)(e - first), item);
        }
        first = last;
    }
    return 0;
}

/* route's result: {id: inbox} for every listening robot in ids' order (as
 * ``{rid: [] for rid in ids if rid not in muted}`` orders it), its box or []. */
static PyObject *inboxes_of(PyObject **ids, size_t n, const unsigned char *listening,
                            PyObject **boxes) {
    PyObject *inboxes = PyDict_New();
    if (inboxes == NULL) return NULL;
    for (size_t i = 0; i < n; i++) {
        if (listening != NULL && !listening[i]) continue;
        PyObject *box = boxes != NULL && boxes[i] != NULL ? (Py_INCREF(boxes[i]), boxes[i])
                                                          : PyList_New(0);
        int rc = box == NULL ? -1 : PyDict_SetItem(inboxes, ids[i], box);
        Py_XDECREF(box);
        if (rc < 0) { Py_DECREF(inboxes); return NULL; }
    }
    return inboxes;
}

/* Scratch of one route call, freed in one place. */
typedef struct {
    PyObject *ids_fast;
    PyObject **payload, **dist_of, **boxes;     /* owned references (or NULL) */
    size_t n_payload, n_dist, n_boxes;
    unsigned char *sending, *listening;
    int64_t *keys, *rank;
    subcdm_delivery *dl;
    Py_buffer poses;
    int have_poses, have_pairs;
    pair_views pairs;
    subcdm_pairs own;
} route_scratch;

static void route_free(route_scratch *rs) {
    Py_XDECREF(rs->ids_fast);
    for (size_t i = 0; rs->payload != NULL && i < rs->n_payload; i++) Py_XDECREF(rs->payload[i]);
    for (size_t i = 0; rs->dist_of != NULL && i < rs->n_dist; i++) Py_XDECREF(rs->dist_of[i]);
    for (size_t i = 0; rs->boxes != NULL && i < rs->n_boxes; i++) Py_XDECREF(rs->boxes[i]);
    free(rs->payload); free(rs->dist_of); free(rs->boxes);
    free(rs->sending); free(rs->listening); free(rs->keys); free(rs->rank); free(rs->dl);
    if (rs->have_poses) PyBuffer_Release(&rs->poses);
    if (rs->have_pairs) release_pairs(&rs->pairs);
    subcdm_pairs_free(&rs->own);
}

/* Who sends (a payload that is not None, not muted; kept in rs->payload) and
 * who listens. Returns whether anyone sends, 2 if some id is not an exact
 * int (numpy's turn), or -1 on error. */
static int senders(PyObject **items, size_t n, PyObject *outboxes, PyObject *muted,
                   route_scratch *rs) {
    int any_muted = PyObject_IsTrue(muted);
    if (any_muted < 0) return -1;
    rs->sending = malloc(n ? n : 1);
    rs->listening = any_muted ? malloc(n ? n : 1) : NULL;
    rs->payload = calloc(n ? n : 1, sizeof *rs->payload);
    rs->n_payload = n;
    if (rs->sending == NULL || (any_muted && rs->listening == NULL) || rs->payload == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    int any = 0;
    for (size_t i = 0; i < n; i++) {
        if (!PyLong_CheckExact(items[i])) return 2;
        int listens = 1;
        if (any_muted) {
            int in = PySequence_Contains(muted, items[i]);
            if (in < 0) return -1;
            listens = !in;
            rs->listening[i] = (unsigned char)listens;
        }
        PyObject *payload = PyDict_GetItemWithError(outboxes, items[i]);
        if (payload == NULL && PyErr_Occurred()) return -1;
        rs->sending[i] = payload != NULL && payload != Py_None && listens;
        if (rs->sending[i]) { Py_INCREF(payload); rs->payload[i] = payload; }
        any |= rs->sending[i];
    }
    return any;
}

/* route(ids, by_index, poses, outboxes, muted, comm_range, drop, rng, pairs,
 * pairs_range) -> inboxes: rangegate.route for a tick whose broadcasts go out
 * (the caller checks comm.period). ``by_index``: True, False or None (then
 * checked). NotImplemented when the ids or the arrays are of a kind only the
 * numpy code takes. */
static PyObject *py_route(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *ids, *by_index_obj, *poses, *outboxes, *muted, *range_obj, *rng, *pairs,
        *pairs_range_obj;
    double drop;
    if (!PyArg_ParseTuple(args, "OOOO!OOdOOO", &ids, &by_index_obj, &poses, &PyDict_Type,
                          &outboxes, &muted, &range_obj, &drop, &rng, &pairs, &pairs_range_obj))
        return NULL;
    route_scratch rs;
    memset(&rs, 0, sizeof rs);
    PyObject *result = NULL;
    double range = PyFloat_AsDouble(range_obj);
    if (range == -1.0 && PyErr_Occurred()) return NULL;
    rs.ids_fast = PySequence_Fast(ids, "ids: expected a sequence");
    if (rs.ids_fast == NULL) return NULL;
    size_t n = (size_t)PySequence_Fast_GET_SIZE(rs.ids_fast);
    PyObject **items = PySequence_Fast_ITEMS(rs.ids_fast);
    int any = senders(items, n, outboxes, muted, &rs);
    if (any < 0) goto done;
    if (any == 2) { result = Py_NotImplemented; goto done; }
    if (!any) { result = inboxes_of(items, n, rs.listening, NULL); goto done; }
    /* the pairs: the caller's (checked and filtered by range) or a search */
    size_t stride, np_;
    if (get_rows(poses, &rs.poses, 3, "poses", &np_, &stride) < 0) {
        PyErr_Clear();              /* poses of another dtype or layout: numpy's turn */
        result = Py_NotImplemented;
        goto done;
    }
    rs.have_poses = 1;
    if (np_ != n) { PyErr_SetString(PyExc_ValueError, "poses: expected one per id"); goto done; }
    const int64_t *pa, *pb;
    const double *pd;
    size_t m;
    if (pairs == Py_None) {
        if (subcdm_pairs_within(rs.poses.buf, stride, n, range, &rs.own) < 0) {
            PyErr_NoMemory();
            goto done;
        }
        pa = rs.own.a; pb = rs.own.b; pd = rs.own.d; m = rs.own.len;
    } else {
        double pairs_range = PyFloat_AsDouble(pairs_range_obj);
        if (pairs_range == -1.0 && PyErr_Occurred()) goto done;
        if (!(pairs_range >= range)) {
            PyErr_Format(PyExc_ValueError, "pairs within %S m cannot serve a %S m radio",
                         pairs_range_obj, range_obj);
            goto done;
        }
        PyObject *pt = PySequence_Fast(pairs, "pairs: expected (a, b, d)");
        if (pt == NULL) goto done;
        if (PySequence_Fast_GET_SIZE(pt) != 3) {
            Py_DECREF(pt);
            PyErr_SetString(PyExc_ValueError, "pairs: expected (a, b, d)");
            goto done;
        }
        PyObject **pi = PySequence_Fast_ITEMS(pt);
        int rc = get_pairs(pi[0], pi[1], pi[2], &rs.pairs, n);
        Py_DECREF(pt);
        if (rc == -2) goto done;
        if (rc < 0) {
            PyErr_Clear();          /* arrays of another dtype or layout: numpy's turn */
            result = Py_NotImplemented;
            goto done;
        }
        rs.have_pairs = 1;
        pa = rs.pairs.a.buf; pb = rs.pairs.b.buf; pd = rs.pairs.d.buf; m = rs.pairs.m;
    }
    /* ids that are not 0..n-1: sort keys from the ids */
    int by_index;
    if (by_index_obj == Py_None) {
        by_index = 1;
        for (size_t i = 0; i < n && by_index; i++) {
            int overflow = 0;
            by_index = PyLong_Check(items[i])
                       && PyLong_AsLongLongAndOverflow(items[i], &overflow) == (long long)i
                       && !overflow;
        }
        if (PyErr_Occurred()) goto done;
    } else {
        by_index = PyObject_IsTrue(by_index_obj);
        if (by_index < 0) goto done;
    }
    if (!by_index) {
        rs.keys = malloc((n ? n : 1) * sizeof *rs.keys);
        rs.rank = malloc((n ? n : 1) * sizeof *rs.rank);
        if (rs.keys == NULL || rs.rank == NULL) { PyErr_NoMemory(); goto done; }
        int rc = id_ranks(items, n, rs.keys, rs.rank);
        if (rc < 0) goto done;
        if (rc > 0) { result = Py_NotImplemented; goto done; }
    }
    rs.dl = malloc((m > 0 ? 2 * m : 1) * sizeof *rs.dl);
    if (rs.dl == NULL) { PyErr_NoMemory(); goto done; }
    /* (sender, receiver) order matters only for the drop draws */
    int draws_needed = drop > 0.0;
    long k = subcdm_deliveries(pa, pb, pd, m, range, n, rs.sending, rs.listening, rs.rank,
                               draws_needed, rs.dl);
    if (k < 0) { PyErr_NoMemory(); goto done; }
    if (k > 0 && draws_needed) {
        /* one draw per delivery, in (sender, receiver) order */
        PyObject *draws = PyObject_CallMethod(rng, "random", "n", (Py_ssize_t)k);
        if (draws == NULL) goto done;
        Py_buffer dv;
        if (get_buffer(draws, &dv, 'd', "rng.random") < 0) { Py_DECREF(draws); goto done; }
        const double *r = dv.buf;
        long kept = 0;
        for (long e = 0; e < k; e++)
            if (r[e] >= drop) rs.dl[kept++] = rs.dl[e];
        PyBuffer_Release(&dv);
        Py_DECREF(draws);
        k = kept;
    }
    if (subcdm_sort_by_receiver(rs.dl, (size_t)k, n, rs.rank, draws_needed) < 0) {
        PyErr_NoMemory();
        goto done;
    }
    rs.dist_of = calloc(m ? m : 1, sizeof *rs.dist_of);
    rs.n_dist = m;
    if (rs.dist_of == NULL) { PyErr_NoMemory(); goto done; }
    rs.boxes = calloc(n ? n : 1, sizeof *rs.boxes);
    rs.n_boxes = n;
    if (rs.boxes == NULL) { PyErr_NoMemory(); goto done; }
    if (fill_boxes(rs.dl, (size_t)k, rs.poses.buf, stride, items, rs.payload, rs.dist_of,
                   rs.boxes) < 0)
        goto done;
    result = inboxes_of(items, n, rs.listening, rs.boxes);
done:
    if (result == Py_NotImplemented) Py_INCREF(result);    /* the rest are new references */
    route_free(&rs);
    return result;
}

/* senses(tick, ground, rows, Sense) -> [Sense(tick, ground[k], rows[k])]:
 * World.sense's ``tuple.__new__(Sense, (tick, g, row))`` per robot, allocated
 * as tuple.__new__ allocates a subclass instance, without a call per robot. */
static PyObject *py_senses(PyObject *self, PyObject *args) {
    (void)self;
    PyObject *tick, *ground, *rows;
    PyTypeObject *type;
    if (!PyArg_ParseTuple(args, "OO!O!O!", &tick, &PyList_Type, &ground, &PyList_Type, &rows,
                          &PyType_Type, &type)) return NULL;
    if (!PyType_IsSubtype(type, &PyTuple_Type) || type->tp_basicsize != PyTuple_Type.tp_basicsize
        || type->tp_itemsize != PyTuple_Type.tp_itemsize) {
        PyErr_SetString(PyExc_TypeError, "senses: expected a tuple subclass without fields");
        return NULL;
    }
    Py_ssize_t n = PyList_GET_SIZE(ground);
    if (PyList_GET_SIZE(rows) != n) {
        PyErr_SetString(PyExc_ValueError, "senses: ground and rows differ in length");
        return NULL;
    }
    PyObject *out = PyList_New(n);
    if (out == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *sense = type->tp_alloc(type, 3);
        if (sense == NULL) { Py_DECREF(out); return NULL; }
        PyObject *g = PyList_GET_ITEM(ground, i), *r = PyList_GET_ITEM(rows, i);
        Py_INCREF(tick); Py_INCREF(g); Py_INCREF(r);
        PyTuple_SET_ITEM(sense, 0, tick);
        PyTuple_SET_ITEM(sense, 1, g);
        PyTuple_SET_ITEM(sense, 2, r);
        PyList_SET_ITEM(out, i, sense);
    }
    return out;
}

PyMethodDef subcdm_sense_methods[] = {
    {"senses", py_senses, METH_VARARGS,
     "senses(tick, ground, rows, Sense) -> list of Sense(tick, ground[k], rows[k])."},
    {"pairs_within", py_pairs_within, METH_VARARGS,
     "pairs_within(points, radius) -> (a, b, d) bytes: every pair within radius, unordered."},
    {"ground_codes", py_ground_codes, METH_VARARGS,
     "ground_codes(poses, white_bits, tile, cells) -> bytearray of int64 ground codes."},
    {"ground_readings", py_ground_readings, METH_VARARGS,
     "ground_readings(poses, white_bits, tile, cells, patterns, flip) -> list of patterns."},
    {"proximity_rows", py_proximity_rows, METH_VARARGS,
     "proximity_rows(poses, radius, reach, size, a, b, d) -> (best bytearray, near bytes)."},
    {"proximity_lists", py_proximity_lists, METH_VARARGS,
     "proximity_lists(poses, radius, reach, size, a, b, d, nothing) -> (rows, near)."},
    {"route", py_route, METH_VARARGS,
     "route(ids, by_index, poses, outboxes, muted, range, drop, rng, pairs, pairs_range) "
     "-> inboxes; NotImplemented: use the numpy code."},
    {NULL, NULL, 0, NULL},
};
