/* Sensing, neighbour pairs and the radio route in plain C (sense.c), for the
 * Python bindings in sense.c and for other parts of the kernel (bank.c).
 *
 * Every function repeats the IEEE operations of its Python/numpy original in
 * the same order (world/spatial.py, world/sensors.py, world/floor.py,
 * world/rangegate.py), so the results are bit-identical. Points are rows of
 * doubles: x at row[0], y at row[1], theta at row[2] where used; ``stride`` is
 * the row length in doubles (3 for the World's (N, 3) poses). */
#ifndef SUBCDM_SENSE_H
#define SUBCDM_SENSE_H
#include <stddef.h>
#include <stdint.h>

#define SUBCDM_PROXIMITY_COUNT 24

/* Unordered pairs (a[k] < b[k]) and their distances; grown by the callee. */
typedef struct {
    int64_t *a, *b;
    double *d;
    size_t len, cap;
} subcdm_pairs;

/* Every pair with hypot(xi - xj, yi - yj) <= radius and that distance (in no
 * particular order): spatial.pairs_within's set. 0, or -1 when out of memory. */
int subcdm_pairs_within(const double *pts, size_t stride, size_t n, double radius,
                        subcdm_pairs *out);
void subcdm_pairs_free(subcdm_pairs *p);

/* codes[k] = 8 w0 + 4 w1 + 2 w2 + w3 of robot k's ground sensors (w = 1 on a
 * white tile), sensors.py's ``floor.white_bits(_sensor_xy(poses)) @ _CODE_WEIGHTS``.
 * white_bits: the floor's flat [ix * cells + iy] table, 1 white, 0 black. */
void subcdm_ground_codes(const double *poses, size_t stride, size_t n, const int64_t *white_bits,
                         int64_t cells, double tile, int64_t *codes);

/* sensors.proximity_rows, for the robots that may see something only: their
 * sorted indices in near_idx (room for n) and their rows in *rows (k x 24,
 * malloc'd here, the caller frees; rows of all other robots are zero). a, b,
 * d: pairs of the poses within some R >= 2 radius + reach (farther ones are
 * skipped). Returns k, or -1 when out of memory. */
long subcdm_proximity_near(const double *poses, size_t stride, size_t n, double radius,
                           double reach, double size, const int64_t *a, const int64_t *b,
                           const double *d, size_t m, int64_t *near_idx, double **rows);

/* One directed delivery of the radio: robot indices, the pair's distance and
 * the pair's index in (a, b, d). */
typedef struct {
    int64_t src, dst;
    double dist;
    int64_t pair;
} subcdm_delivery;

/* rangegate.route, first half: the deliveries src -> dst of the pairs with
 * d <= range whose sender is sending and receiver listening (NULL: everyone),
 * sorted by (rank[src], rank[dst]) if by_sender (the order of the drop draws;
 * rank: the order of the robots' ids, a permutation of 0..n-1; NULL: the
 * indices), else in the pairs' order. out: room for 2 m. Returns the count,
 * or -1 when out of memory. */
long subcdm_deliveries(const int64_t *a, const int64_t *b, const double *d, size_t m,
                       double range, size_t n, const unsigned char *sending,
                       const unsigned char *listening, const int64_t *rank, int by_sender,
                       subcdm_delivery *out);

/* Second half: the deliveries sorted by (rank[dst], rank[src]), in place
 * (by_sender: they are sorted by (rank[src], rank[dst]) already, so one stable
 * pass suffices). 0 or -1 when out of memory. */
int subcdm_sort_by_receiver(subcdm_delivery *dl, size_t k, size_t n, const int64_t *rank,
                            int by_sender);

/* The bearing of src seen from dst in dst's frame, in [-pi, pi):
 * ``(atan2(ys - yr, xs - xr) - theta_r + pi) % (2 pi) - pi`` as numpy computes it. */
double subcdm_bearing(const double *poses, size_t stride, int64_t src, int64_t dst);

#endif
