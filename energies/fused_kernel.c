/* The fused guidance step's three hot loops and the demo path's alignment, for
 * energies/fused_native.py (loaded by ctypes).
 *
 * The same mathematics as energies/fused_numpy.py (HostKinematics.evaluate and .vjp, and
 * _HostCollision), one configuration and one sphere at a time in double precision, so that a
 * step costs its arithmetic (tens of microseconds) instead of ~100 array operations. Every
 * array is C-contiguous; shapes are in the comments, N configurations, F frames, J joints,
 * P points (sphere centres), T stacked gradients. Grids may be float or double (is_double).
 * No allocation, no globals: safe to call from several threads at once. Built with OpenMP
 * (setup.py), the loops over configurations and points run on the `threads` each call is given
 * (fused_native.py passes torch.get_num_threads(); torch's libgomp is the one loaded); each sum
 * keeps its serial order, so the results are the same on any number of threads.
 */
#include <math.h>
#include <stddef.h>
#ifdef _OPENMP
#include <omp.h>
#endif

/* The largest tree and union the fixed-size scratch arrays hold; a call beyond them does nothing
 * and returns -1 (the caller checks first, see fused_native.py). */
#define MAX_FRAMES 64
#define MAX_FIELDS 16
/* Below this much work a call stays on one thread (a parallel region costs a few microseconds). */
#define PARALLEL_WORK 2048

/* 1 when these loops were built with OpenMP (then each call runs on the `threads` it is given),
 * 0 when they run on one thread. */
int built_with_openmp(void) {
#ifdef _OPENMP
    return 1;
#else
    return 0;
#endif
}

static inline double read(const void *array, long i, int is_double) {
    return is_double ? ((const double *)array)[i] : (double)((const float *)array)[i];
}

/* q (N, J) -> rot (N, F, 3, 3), pos (N, F, 3), points (N, 3, P).
 * terms (F, 4, 16): base, sin, 1 - cos and slide terms of each frame's anchor-to-frame
 * transform; anchor (F,): the frame it hangs from, -1 for the root; sequence (F,): an order in
 * which every anchor comes before its frames; local_points (P, 4): each point in its frame's
 * homogeneous coordinates. Every local transform's bottom row is (0, 0, 0, 1) (checked by the
 * caller), so a world transform is kept as its 3 x 4 top. */
int fk_evaluate(long n, long joints, long frames, long points, const double *q,
                 const long *frame_slot, const long *anchor, const long *sequence,
                 const double *terms, const long *point_frame, const double *local_points,
                 double *rot, double *pos, double *out_points, int threads) {
    unsigned char moves[MAX_FRAMES];
    if (frames > MAX_FRAMES || joints > MAX_FRAMES) return -1;
    for (long f = 0; f < frames; f++) {
        moves[f] = 0;
        for (int e = 16; e < 64; e++) moves[f] |= terms[f * 64 + e] != 0.0;
    }
#pragma omp parallel for schedule(static) num_threads(threads) if (n * (frames + points) >= PARALLEL_WORK)
    for (long i = 0; i < n; i++) {
        double world[MAX_FRAMES][12];
        const double *qi = q + i * joints;
        double sines[MAX_FRAMES], versines[MAX_FRAMES]; /* sin q and 1 - cos q, once per joint */
        for (long j = 0; j < joints; j++) {
            sines[j] = sin(qi[j]);
            versines[j] = 1.0 - cos(qi[j]);
        }
        for (long k = 0; k < frames; k++) {
            long f = sequence[k];
            long slot = frame_slot[f];
            double local[16];
            const double *t = terms + f * 64;
            if (moves[f]) {
                double v = qi[slot], sv = sines[slot], cv = versines[slot];
                for (int e = 0; e < 16; e++)
                    local[e] = t[e] + sv * t[16 + e] + cv * t[32 + e] + v * t[48 + e];
            } else { /* a fixed frame: its sin, cos and slide terms are zero */
                for (int e = 0; e < 16; e++) local[e] = t[e];
            }
            double *w = world[f];
            if (anchor[f] < 0) {
                for (int e = 0; e < 12; e++) w[e] = local[e];
            } else {
                const double *a = world[anchor[f]];
                for (int r = 0; r < 3; r++)
                    for (int c = 0; c < 4; c++)
                        w[r * 4 + c] = a[r * 4] * local[c] + a[r * 4 + 1] * local[4 + c] +
                                       a[r * 4 + 2] * local[8 + c] + a[r * 4 + 3] * local[12 + c];
            }
        }
        for (long f = 0; f < frames; f++) {
            const double *w = world[f];
            double *r = rot + (i * frames + f) * 9;
            double *p = pos + (i * frames + f) * 3;
            for (int a = 0; a < 3; a++) {
                for (int b = 0; b < 3; b++) r[a * 3 + b] = w[a * 4 + b];
                p[a] = w[a * 4 + 3];
            }
        }
        double *out = out_points + i * 3 * points;
        for (long j = 0; j < points; j++) {
            const double *w = world[point_frame[j]];
            const double *x = local_points + j * 4;
            for (int a = 0; a < 3; a++)
                out[a * points + j] = w[a * 4] * x[0] + w[a * 4 + 1] * x[1] +
                                      w[a * 4 + 2] * x[2] + w[a * 4 + 3] * x[3];
        }
    }
    return 0;
}

static inline void cross(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* Adds the force f and moment m to every joint j with below[j] (the joints above a point or
 * frame). */
static inline void add_below(const unsigned char *below, long joints, const double *f,
                             const double *m, double force[][3], double moment[][3]) {
    for (long j = 0; j < joints; j++) {
        if (!below[j]) continue;
        for (int a = 0; a < 3; a++) {
            force[j][a] += f[a];
            moment[j][a] += m[a];
        }
    }
}

/* (T, N, J) joint gradients of T stacked gradients on frame `frame`'s rotation (T, N, 3, 3) and
 * origin (T, N, 3) and on the points (T, N, 3, P); a NULL gradient is zero. A point passes each
 * joint above it the force g and the moment p x g; a joint's effort is the moment about its
 * axis (revolute) or the force along it (prismatic). points_below (P, J) and frame_below (F, J):
 * 1 where the point or frame lies below the frame joint j drives. */
int fk_vjp(long count, long n, long joints, long frames, long points, long frame,
            const double *rot, const double *pos, const double *pts, const double *grad_rot,
            const double *grad_pos, const double *grad_points, const long *moving,
            const double *axis, const double *revolute, const unsigned char *points_below,
            const unsigned char *frame_below, double *out, int threads) {
    if (joints > MAX_FRAMES) return -1;
#pragma omp parallel for schedule(dynamic, 8) num_threads(threads) \
    if (count * n * points >= PARALLEL_WORK)
    for (long ti = 0; ti < count * n; ti++) {
        long t = ti / n, i = ti % n;
        double force[MAX_FRAMES][3], moment[MAX_FRAMES][3];
        for (long j = 0; j < joints; j++)
            force[j][0] = force[j][1] = force[j][2] = moment[j][0] = moment[j][1] =
                moment[j][2] = 0.0;
        if (grad_points != NULL) {
            const double *g = grad_points + (t * n + i) * 3 * points;
            const double *p = pts + i * 3 * points;
            for (long k = 0; k < points; k++) {
                double gk[3] = {g[k], g[points + k], g[2 * points + k]};
                if (gk[0] == 0.0 && gk[1] == 0.0 && gk[2] == 0.0) continue;
                double pk[3] = {p[k], p[points + k], p[2 * points + k]};
                double m[3];
                cross(pk, gk, m);
                add_below(points_below + k * joints, joints, gk, m, force, moment);
            }
        }
        if (grad_rot != NULL || grad_pos != NULL) {
            double direct[3] = {0.0, 0.0, 0.0};
            double gp[3] = {0.0, 0.0, 0.0};
            if (grad_rot != NULL) { /* vex of the skew part of R G^T, R's rows r_a */
                const double *r = rot + (i * frames + frame) * 9;
                const double *g = grad_rot + (t * n + i) * 9;
                for (int c = 0; c < 3; c++) {
                    direct[0] += r[3 + c] * g[6 + c] - r[6 + c] * g[3 + c];
                    direct[1] += r[6 + c] * g[c] - r[c] * g[6 + c];
                    direct[2] += r[c] * g[3 + c] - r[3 + c] * g[c];
                }
            }
            if (grad_pos != NULL) {
                const double *o = pos + (i * frames + frame) * 3;
                const double *g = grad_pos + (t * n + i) * 3;
                double m[3];
                cross(o, g, m);
                for (int a = 0; a < 3; a++) {
                    direct[a] += m[a];
                    gp[a] = g[a];
                }
            }
            add_below(frame_below + frame * joints, joints, gp, direct, force, moment);
        }
        double *o_t = out + (t * n + i) * joints;
        for (long j = 0; j < joints; j++) {
            const double *r = rot + (i * frames + moving[j]) * 9;
            const double *o = pos + (i * frames + moving[j]) * 3;
            const double *x = axis + j * 3;
            double world_axis[3], lever[3], effort[3];
            for (int a = 0; a < 3; a++)
                world_axis[a] = r[a * 3] * x[0] + r[a * 3 + 1] * x[1] + r[a * 3 + 2] * x[2];
            cross(o, force[j], lever);
            for (int a = 0; a < 3; a++)
                effort[a] = revolute[j] * (moment[j][a] - lever[a]) +
                            (1.0 - revolute[j]) * force[j][a];
            o_t[j] = world_axis[0] * effort[0] + world_axis[1] * effort[1] +
                     world_axis[2] * effort[2];
        }
    }
    return 0;
}

/* A voxel distance field as _HostVoxels reads it: grid centres from `first` to `last`, spacing
 * voxel_size, dims (X, Y, Z) of centres; cell_minimum ((X-1)(Y-1)(Z-1)) the least distance at
 * each cell's 8 centres; values (X Y Z) and gradients (3, X Y Z). */
typedef struct {
    double first[3], last[3], last_cell[3], voxel_size;
    long dims[3];
    const void *cell_minimum, *values, *gradients;
    int is_double;
} Voxels;

/* Where point x lies in a voxel field: its offset from the grid's box, the length of that
 * offset, its position in voxels from the first centre and the cell holding it. */
typedef struct {
    double offset[3], position[3], length;
    long cell[3];
} Located;

static void locate(const Voxels *v, double inverse_size, const double *x, Located *at) {
    for (int a = 0; a < 3; a++) {
        /* comparisons, not fmin/fmax (library calls here); a NaN coordinate stays NaN */
        double inside = x[a] < v->first[a] ? v->first[a] : x[a];
        inside = inside > v->last[a] ? v->last[a] : inside;
        at->offset[a] = x[a] - inside;
        at->position[a] = (inside - v->first[a]) * inverse_size;
        /* position >= 0, so truncation is floor; NaN goes to cell 0 before the cast */
        double cell = at->position[a] >= 0.0 ? at->position[a] : 0.0;
        cell = cell > v->last_cell[a] ? v->last_cell[a] : cell;
        at->cell[a] = (long)cell;
    }
    const double *o = at->offset;
    at->length = sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2] + 1e-12);
}

/* The lower bound of the distance at a located point: its cell's least corner distance plus the
 * distance to the box (_HostVoxels.bounded). */
static double voxel_bound(const Voxels *v, const Located *at) {
    long flat = (at->cell[0] * (v->dims[1] - 1) + at->cell[1]) * (v->dims[2] - 1) + at->cell[2];
    return read(v->cell_minimum, flat, v->is_double) + (at->length - 1e-6);
}

/* The trilinear distance at a located point and, when slope != NULL, its slope
 * (_HostVoxels.value_and_slope). */
static double voxel_distance(const Voxels *v, const Located *at, double *slope) {
    double pairs[2][3];
    for (int a = 0; a < 3; a++) {
        double fraction = at->position[a] - (double)at->cell[a];
        pairs[0][a] = 1.0 - fraction;
        pairs[1][a] = fraction;
    }
    long y = v->dims[1], z = v->dims[2];
    long lowest = (at->cell[0] * y + at->cell[1]) * z + at->cell[2];
    long points = v->dims[0] * y * z;
    double value = 0.0, gradient[3] = {0.0, 0.0, 0.0};
    for (int a = 0; a < 2; a++)
        for (int b = 0; b < 2; b++)
            for (int c = 0; c < 2; c++) {
                double w = pairs[a][0] * pairs[b][1] * pairs[c][2];
                long corner = lowest + a * y * z + b * z + c;
                value += w * read(v->values, corner, v->is_double);
                if (slope != NULL)
                    for (int k = 0; k < 3; k++)
                        gradient[k] += w * read(v->gradients, k * points + corner, v->is_double);
            }
    if (slope != NULL) {
        double inverse_length = 1.0 / at->length;
        for (int k = 0; k < 3; k++)
            slope[k] = gradient[k] * (at->offset[k] == 0.0 ? 1.0 : 0.0) +
                       at->offset[k] * inverse_length;
    }
    return value + (at->length - 1e-6);
}

/* The collision barrier of points (3, P), p = configuration * S + sphere, against the union of
 * voxel fields, spheres (K, 4: centre, radius) and planes (z = height): per point
 * -log(clip(c / d, floor, 1)) + max(floor - c / d, 0) / floor of its clearance c (the least
 * field distance minus the sphere's radius), times its weight; summed per batch entry (each
 * holds `per_batch` points) into energy (B,), each point's kept in point_energy (P,) on the way.
 * With slope != NULL, dE/dpoint (3, P) too. A point whose lower bound exceeds reach[s]
 * (barrier + radius + margin) adds nothing. */
int collision(long total, long spheres, long per_batch, const double *pts, long voxel_count,
               const Voxels *voxels, long sphere_count, const double *sphere_fields,
               long plane_count, const double *planes, const double *radii,
               const double *barrier, const double *weights, const double *reach, double floor_,
               double no_obstacle, double *point_energy, double *energy, double *slope,
               int threads) {
    if (voxel_count + sphere_count + plane_count > MAX_FIELDS) return -1;
    double inverse_size[MAX_FIELDS];
    for (long k = 0; k < voxel_count; k++) inverse_size[k] = 1.0 / voxels[k].voxel_size;
    const int fields = (int)(voxel_count + sphere_count + plane_count);
    /* points in parallel (in blocks: the spheres near an obstacle cluster in a few
     * configurations), each one's energy kept, then summed per batch entry in order */
#pragma omp parallel for schedule(dynamic, 256) num_threads(threads) if (total >= PARALLEL_WORK)
    for (long p = 0; p < total; p++) {
        double values[MAX_FIELDS], slopes[MAX_FIELDS][3];
        Located at[MAX_FIELDS];
        point_energy[p] = 0.0;
        long s = p % spheres;
        double x[3] = {pts[p], pts[total + p], pts[2 * total + p]};
        double bound = no_obstacle;
        for (long k = 0; k < voxel_count; k++) {
            locate(&voxels[k], inverse_size[k], x, &at[k]);
            double lower = voxel_bound(&voxels[k], &at[k]);
            bound = k == 0 || lower < bound ? lower : bound;
        }
        for (long k = 0; k < sphere_count; k++) {
            const double *c = sphere_fields + 4 * k;
            double o[3] = {x[0] - c[0], x[1] - c[1], x[2] - c[2]};
            double length = sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2] + 1e-12);
            values[voxel_count + k] = length - c[3];
            for (int a = 0; a < 3; a++) slopes[voxel_count + k][a] = o[a] / length;
        }
        for (long k = 0; k < plane_count; k++) {
            long slot = voxel_count + sphere_count + k;
            values[slot] = x[2] - planes[k];
            slopes[slot][0] = slopes[slot][1] = 0.0;
            slopes[slot][2] = 1.0;
        }
        for (long k = voxel_count; k < fields; k++)
            bound = k == 0 || values[k] < bound ? values[k] : bound;
        if (slope != NULL) slope[p] = slope[total + p] = slope[2 * total + p] = 0.0;
        if (fields == 0 || !(bound <= reach[s])) continue; /* a NaN point too, as in NumPy */
        for (long k = 0; k < voxel_count; k++)
            values[k] = voxel_distance(&voxels[k], &at[k], slope != NULL ? slopes[k] : NULL);
        double least = values[0];
        for (int k = 1; k < fields; k++) least = values[k] < least ? values[k] : least;
        double clearance = least - radii[s];
        double inverse_d = 1.0 / barrier[s];
        double ratio = clearance * inverse_d;
        double clipped = ratio < floor_ ? floor_ : ratio > 1.0 ? 1.0 : ratio;
        double point = -log(clipped) + (ratio < floor_ ? (floor_ - ratio) / floor_ : 0.0);
        double w = weights != NULL ? weights[s] : 1.0;
        point_energy[p] = point * w;
        if (slope == NULL) continue;
        double d_ratio = (ratio >= floor_ && ratio <= 1.0) ? -1.0 / ratio
                         : ratio < floor_                  ? -1.0 / floor_
                                                           : 0.0;
        double d_clear = d_ratio * w * inverse_d;
        double sum[3] = {0.0, 0.0, 0.0};
        int ties = 0;
        for (int k = 0; k < fields; k++) {
            if (values[k] != least) continue;
            ties++;
            for (int a = 0; a < 3; a++) sum[a] += slopes[k][a];
        }
        for (int a = 0; a < 3; a++) slope[a * total + p] = d_clear * sum[a] / ties;
    }
    /* the serial loop's sums: inactive points add 0.0, which leaves a sum as it is */
    for (long p = 0; p < total; p++) energy[p / per_batch] += point_energy[p];
    return 0;
}

/* The demo path's monotonic alignment (energies/terms/demo_path.py align(), the same steps):
 * points (B, H, 3), path (M, 3), arc (M,) its length along the path; window < 0: none; paper 1:
 * the paper's Algorithm 1, 0: strict. k* has the least squared distance (dx² + dy²) + dz², the
 * first on ties. Writes index (B, H) (M − 1 where unmatched) and matched (B, H). A loop of a few
 * thousand distances, where NumPy's per-waypoint operations cost ~1 ms a chunk. */
int align(long batch, long horizon, long count, const double *points, const double *path,
          const double *arc, long start, double window, int paper, long *index,
          unsigned char *matched) {
    for (long b = 0; b < batch; ++b) {
        long next = start;
        int done = next >= count;
        for (long i = 0; i < horizon; ++i) {
            index[b * horizon + i] = count - 1;
            matched[b * horizon + i] = 0;
        }
        for (long i = 0; i < horizon && !done; ++i) {
            const double *x = points + (b * horizon + i) * 3;
            double reach = window >= 0.0 ? arc[next < count ? next : count - 1] + window : INFINITY;
            long best = -1;
            double least = INFINITY;
            for (long k = next; k < count; ++k) {
                if (arc[k] > reach) continue;
                double dx = x[0] - path[k * 3], dy = x[1] - path[k * 3 + 1];
                double dz = x[2] - path[k * 3 + 2];
                double d = (dx * dx + dy * dy) + dz * dz;
                if (best < 0 || d < least) {
                    best = k;
                    least = d;
                }
            }
            if (best < 0) return -1; /* no point allowed: the window always allows k = next */
            index[b * horizon + i] = best;
            matched[b * horizon + i] = 1;
            if (paper) {
                next = best;
                done = best == count - 1;
            } else {
                next = best + 1;
                done = next >= count;
            }
        }
    }
    return 0;
}

/* The sampler's per-term clip and weighted sum (energies/sampler.py _clipped_host):
 * out (R, D) = sum over t of weights[t] * clip(grads[t]), grads (T, R, D), R rows of D entries.
 * Non-finite entries count as 0; per_entry clamps each to [-alpha, alpha], else each row is
 * scaled to L2 norm at most alpha. In the type of the gradients and in sampler.py's order of
 * operations (a row's squares summed in 32-byte lanes, then the lanes in order), so the result
 * is NumPy's bits. Rows wider than MAX_CLIP_WIDTH return -1. */
#define MAX_CLIP_WIDTH 64
#define CLIP_SUM(NAME, REAL, SQRT)                                                              \
    int NAME(long count, long rows, long width, const REAL *grads, const double *weights,      \
             double alpha, int per_entry, REAL *out) {                                          \
        if (width > MAX_CLIP_WIDTH || width < 1) return -1;                                     \
        const long lanes = width < (long)(32 / sizeof(REAL)) ? width : (long)(32 / sizeof(REAL)); \
        const REAL a = (REAL)alpha, tiny = (REAL)1e-30, one = (REAL)1;                          \
        for (long i = 0; i < rows * width; ++i) out[i] = (REAL)0;                               \
        for (long t = 0; t < count; ++t) {                                                      \
            const REAL w = (REAL)weights[t];                                                    \
            for (long r = 0; r < rows; ++r) {                                                   \
                const REAL *g = grads + (t * rows + r) * width;                                 \
                REAL *o = out + r * width;                                                      \
                REAL clean[MAX_CLIP_WIDTH];                                                     \
                for (long k = 0; k < width; ++k) clean[k] = isfinite(g[k]) ? g[k] : (REAL)0;    \
                if (per_entry) {                                                                \
                    for (long k = 0; k < width; ++k) {                                          \
                        REAL c = clean[k] < -a ? -a : (clean[k] > a ? a : clean[k]);            \
                        o[k] = o[k] + c * w;                                                    \
                    }                                                                           \
                    continue;                                                                   \
                }                                                                               \
                REAL total = (REAL)0;                                                           \
                for (long lane = 0; lane < lanes; ++lane) {                                     \
                    REAL sum = clean[lane] * clean[lane];                                       \
                    for (long k = lane + lanes; k < width; k += lanes) sum = sum + clean[k] * clean[k]; \
                    total = lane == 0 ? sum : total + sum;                                      \
                }                                                                               \
                REAL norm = SQRT(total);                                                        \
                REAL scale = (one / (norm > tiny ? norm : tiny)) * a;                           \
                if (scale > one) scale = one;                                                   \
                for (long k = 0; k < width; ++k) o[k] = o[k] + (clean[k] * scale) * w;          \
            }                                                                                   \
        }                                                                                       \
        return 0;                                                                               \
    }

CLIP_SUM(clip_sum_float, float, sqrtf)
CLIP_SUM(clip_sum_double, double, sqrt)
