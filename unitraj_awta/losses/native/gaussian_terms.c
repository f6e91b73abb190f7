/* Fused Gaussian NLL (+ velocity L1, + L2 distance) with its per-step gradient, for the CPU.
 *
 * Built and loaded by unitraj_awta/losses/native/__init__.py (gcc -O3 -ffast-math -march=native, so the
 * loops over the T steps of one hypothesis are vectorised, exp / log through glibc's libmvec).
 * The formula and the gradients are those of regression._FusedGaussianTerms (docs/method.md §2):
 * with z = (y - mu) / sigma, s = 1 - r^2, Q = zx^2 + zy^2 - 2 r zx zy, H = m / s,
 * U = (r zy - zx) H, V = (r zx - zy) H:
 *   dL/dmu_x = U / sigma_x, dL/dlog_sigma_x = m + zx U, dL/dr = (r (Q / s - 1) - zx zy) H,
 * zero where a clip is active (inclusive bounds, as torch.clamp); dVEL/dv_hat = sign(v_hat - v) m.
 *
 * Layout: pred [A, S, T, C] contiguous (nll and its gradient use channels 0-4, velocity 5-6); target and mask as (possibly broadcast, stride 0) strided views
 * [A, S, T, Ct] and [A, S, T]; outputs nll / vel / dist [A, S]; unit_grad [A, S, T, C] contiguous, the
 * gradient of every channel for an upstream gradient of 1 (channels beyond those used are zero).
 * Rows a0 .. a1 - 1 of the first dimension are processed (the caller splits them across threads).
 */
#include <math.h>
#include <stdlib.h>

/* REAL, EXP, LOG, SQRT, FABS and the names come from the compiler's -D flags (one build per dtype). */
#ifndef REAL
#define REAL float
#define EXP expf
#define LOG logf
#define SQRT sqrtf
#define FABS fabsf
#define FMIN fminf
#define FMAX fmaxf
#endif

#define LOG_STD_MIN (-1.609)
#define LOG_STD_MAX 5.0
#define RHO_LIMIT 0.5

/* The value terms and the unit gradient of one hypothesis' T steps (contiguous, de-interleaved). */
static void one_row(long T, const REAL *restrict mx, const REAL *restrict my, const REAL *restrict lx0,
                    const REAL *restrict ly0, const REAL *restrict r0, const REAL *restrict yx,
                    const REAL *restrict yy, const REAL *restrict m, REAL *restrict o0, REAL *restrict o1,
                    REAL *restrict o2, REAL *restrict o3, REAL *restrict o4, REAL *nll, REAL *dist) {
    REAL acc_nll = 0, acc_d = 0;
    for (long t = 0; t < T; ++t) {
        const REAL a = lx0[t], b = ly0[t], c = r0[t], w = m[t];
        const REAL lx = FMIN(FMAX(a, (REAL)LOG_STD_MIN), (REAL)LOG_STD_MAX);
        const REAL ly = FMIN(FMAX(b, (REAL)LOG_STD_MIN), (REAL)LOG_STD_MAX);
        const REAL r = FMIN(FMAX(c, (REAL)-RHO_LIMIT), (REAL)RHO_LIMIT);
        const REAL kx = lx == a ? 1 : 0, ky = ly == b ? 1 : 0, kr = r == c ? 1 : 0;
        const REAL ex = EXP(-lx), ey = EXP(-ly);
        const REAL dx = yx[t] - mx[t], dy = yy[t] - my[t];
        acc_d += SQRT(dx * dx + dy * dy) * w;
        const REAL zx = dx * ex, zy = dy * ey;
        const REAL sr = 1 - r * r, inv = 1 / sr, zz = zx * zy;
        const REAL q = zx * zx + zy * zy - 2 * r * zz;
        acc_nll += (lx + ly + (REAL)0.5 * LOG(sr) + (REAL)0.5 * q * inv) * w;
        const REAL h = w * inv;
        const REAL u = (r * zy - zx) * h, v = (r * zx - zy) * h;
        o0[t] = u * ex;
        o1[t] = v * ey;
        o2[t] = (w + zx * u) * kx;
        o3[t] = (w + zy * v) * ky;
        o4[t] = (r * (q * inv - 1) - zz) * h * kr;
    }
    *nll = acc_nll;
    *dist = acc_d;
}

static REAL one_row_velocity(long T, const REAL *restrict vx, const REAL *restrict vy, const REAL *restrict yvx,
                             const REAL *restrict yvy, const REAL *restrict m, REAL *restrict o5,
                             REAL *restrict o6) {
    REAL acc = 0;
    for (long t = 0; t < T; ++t) {
        const REAL dvx = vx[t] - yvx[t], dvy = vy[t] - yvy[t];
        acc += (FABS(dvx) + FABS(dvy)) * m[t];
        o5[t] = (REAL)((dvx > 0) - (dvx < 0)) * m[t];
        o6[t] = (REAL)((dvy > 0) - (dvy < 0)) * m[t];
    }
    return acc;
}

/* De-interleave / interleave with the channel count known at compile time (the common layouts). */
static void gather5(long T, const REAL *restrict p, REAL *restrict a, REAL *restrict b, REAL *restrict c,
                    REAL *restrict d, REAL *restrict e) {
    for (long t = 0; t < T; ++t) {
        a[t] = p[5 * t]; b[t] = p[5 * t + 1]; c[t] = p[5 * t + 2]; d[t] = p[5 * t + 3]; e[t] = p[5 * t + 4];
    }
}

static void gather7(long T, const REAL *restrict p, REAL *restrict a, REAL *restrict b, REAL *restrict c,
                    REAL *restrict d, REAL *restrict e, REAL *restrict f, REAL *restrict g) {
    for (long t = 0; t < T; ++t) {
        a[t] = p[7 * t]; b[t] = p[7 * t + 1]; c[t] = p[7 * t + 2]; d[t] = p[7 * t + 3]; e[t] = p[7 * t + 4];
        f[t] = p[7 * t + 5]; g[t] = p[7 * t + 6];
    }
}

static void scatter5(long T, REAL *restrict p, const REAL *restrict a, const REAL *restrict b,
                     const REAL *restrict c, const REAL *restrict d, const REAL *restrict e) {
    for (long t = 0; t < T; ++t) {
        p[5 * t] = a[t]; p[5 * t + 1] = b[t]; p[5 * t + 2] = c[t]; p[5 * t + 3] = d[t]; p[5 * t + 4] = e[t];
    }
}

static void scatter7(long T, REAL *restrict p, const REAL *restrict a, const REAL *restrict b,
                     const REAL *restrict c, const REAL *restrict d, const REAL *restrict e,
                     const REAL *restrict f, const REAL *restrict g) {
    for (long t = 0; t < T; ++t) {
        p[7 * t] = a[t]; p[7 * t + 1] = b[t]; p[7 * t + 2] = c[t]; p[7 * t + 3] = d[t]; p[7 * t + 4] = e[t];
        p[7 * t + 5] = f[t]; p[7 * t + 6] = g[t];
    }
}

void gaussian_forward(const REAL *pred, long S, long T, long C, const REAL *tgt, long ta, long ts, long tt,
                      long tc, const REAL *msk, long ma, long ms, long mt, int velocity, long a0, long a1,
                      REAL *nll, REAL *vel, REAL *dist, REAL *grad) {
    const long nch = velocity ? 7 : 5;
    REAL *w = (REAL *)malloc(sizeof(REAL) * 19 * (size_t)T);
    if (!w) return;
    REAL *x[7], *o[7];
    for (int c = 0; c < 7; ++c) { x[c] = w + c * T; o[c] = w + (7 + c) * T; }
    REAL *yx = w + 14 * T, *yy = w + 15 * T, *yvx = w + 16 * T, *yvy = w + 17 * T, *m = w + 18 * T;
    for (long a = a0; a < a1; ++a) {
        for (long s = 0; s < S; ++s) {
            const long row = a * S + s;
            const REAL *p = pred + row * T * C;
            const REAL *y = tgt + a * ta + s * ts;
            const REAL *mm = msk + a * ma + s * ms;
            if (C == 5 && nch == 5) gather5(T, p, x[0], x[1], x[2], x[3], x[4]);
            else if (C == 7 && nch == 7) gather7(T, p, x[0], x[1], x[2], x[3], x[4], x[5], x[6]);
            else
                for (long t = 0; t < T; ++t)
                    for (long c = 0; c < nch; ++c) x[c][t] = p[t * C + c];
            for (long t = 0; t < T; ++t) {
                yx[t] = y[t * tt];
                yy[t] = y[t * tt + tc];
                m[t] = mm[t * mt];
            }
            REAL d;
            one_row(T, x[0], x[1], x[2], x[3], x[4], yx, yy, m, o[0], o[1], o[2], o[3], o[4], nll + row, &d);
            if (dist) dist[row] = d;
            if (velocity) {
                for (long t = 0; t < T; ++t) {
                    yvx[t] = y[t * tt + 2 * tc];
                    yvy[t] = y[t * tt + 3 * tc];
                }
                vel[row] = one_row_velocity(T, x[5], x[6], yvx, yvy, m, o[5], o[6]);
            }
            REAL *g = grad + row * T * C;
            if (C == 5 && nch == 5) scatter5(T, g, o[0], o[1], o[2], o[3], o[4]);
            else if (C == 7 && nch == 7) scatter7(T, g, o[0], o[1], o[2], o[3], o[4], o[5], o[6]);
            else
                for (long t = 0; t < T; ++t) {
                    for (long c = 0; c < nch; ++c) g[t * C + c] = o[c][t];
                    for (long c = nch; c < C; ++c) g[t * C + c] = 0;
                }
        }
    }
    free(w);
}

/* grad[row, t, c] = unit[row, t, c] * (c < 5 ? g_nll[row] : g_vel[row]) for rows r0 .. r1 - 1. */
void gaussian_backward(const REAL *unit, long T, long C, const REAL *g_nll, const REAL *g_vel, long r0, long r1,
                       REAL *grad) {
    for (long row = r0; row < r1; ++row) {
        const REAL gn = g_nll[row];
        const REAL *u = unit + row * T * C;  /* may alias grad (in-place scaling) */
        REAL *g = grad + row * T * C;
        if (!g_vel || C <= 5) {
            for (long i = 0; i < T * C; ++i) g[i] = u[i] * gn;
        } else {
            const REAL gv = g_vel[row];
            for (long t = 0; t < T; ++t) {
                for (long c = 0; c < 5; ++c) g[t * C + c] = u[t * C + c] * gn;
                for (long c = 5; c < C; ++c) g[t * C + c] = u[t * C + c] * gv;
            }
        }
    }
}
