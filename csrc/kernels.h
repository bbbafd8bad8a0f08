/* kernels.h (private): the O(N) building blocks of the per-step path, inlined into each generated
 * flexarm_nN.c with N a compile-time constant so the compiler specializes (unrolls, vectorizes) them.
 *
 * Structure used (see flexarm.h for the cache layout):
 *  - the flexible block M_qq of M_bar_0 is block tridiagonal in 2x2 node blocks (Hermite elements couple
 *    neighbouring nodes only); its block LDU factors G_j, S_j^-1, H_j are cached;
 *  - M_bar_0 = [[m11_0, g^T], [g, M_qq]]: theta is eliminated by a Schur complement;
 *  - M(u) = M_bar_0 + s e1 e1^T + m d2 d2^T (Appendix A), applied by two rank-one corrections;
 *  - K and D (m11 = m11_0 + m L^2 + q^T D q) are block tridiagonal too, stored by node rows of 2x2 blocks.
 */
#ifndef FLEXARM_KERNELS_H
#define FLEXARM_KERNELS_H

#include "flexarm.h"

#include <math.h>
#include <string.h>

/* The per-step kernels are short sweeps over arrays written just before by scalar stores: compiler
 * auto-vectorization there costs more (store-forwarding stalls, masked tails) than it gains, so the extension
 * is built with -fno-tree-vectorize (build.py) and the kernels use explicit two-lane vectors (one node's
 * displacement and rotation) where they pay. Measured with `flexarm bench`; see README. */

/* Two-lane vectors (GCC/Clang vector extension): one node's (displacement, rotation) pair. */
#if !defined(__GNUC__)
#error "flexarm's kernels use the GCC/Clang vector extension (vector_size); build with gcc or clang"
#endif
typedef double flexarm_v2 __attribute__((vector_size(16)));

static inline flexarm_v2 flexarm_v2_load(const double *p)
{
    flexarm_v2 v;
    memcpy(&v, p, sizeof v);
    return v;
}

static inline void flexarm_v2_store(double *p, flexarm_v2 v)
{
    memcpy(p, &v, sizeof v);
}

/* a . b with two-lane partial sums: a short dependency chain and half the instructions of a scalar loop */
static inline double flexarm_k_dot(int n, const double *restrict a, const double *restrict b)
{
    flexarm_v2 acc0 = {0.0, 0.0}, acc1 = {0.0, 0.0};
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        acc0 += flexarm_v2_load(a + i) * flexarm_v2_load(b + i);
        acc1 += flexarm_v2_load(a + i + 2) * flexarm_v2_load(b + i + 2);
    }
    for (; i + 2 <= n; i += 2) acc0 += flexarm_v2_load(a + i) * flexarm_v2_load(b + i);
    acc0 += acc1;
    double s = acc0[0] + acc0[1];
    if (i < n) s += a[i] * b[i];
    return s;
}

/* z = M_qq^-1 v (v, z of length 2N) by the cached block LDU factors (2x2 blocks stored column-major): two
 * sweeps over the N nodes, each node's pair one two-lane vector. */
static inline void flexarm_k_block_solve(const flexarm_cache *c, int N, const double *restrict v,
                                         double *restrict z)
{
    const double *restrict b = c->blk;
    flexarm_v2 y = flexarm_v2_load(v);
    flexarm_v2_store(z, y);
    for (int j = 1; j < N; ++j) { /* y_j = v_j - G_j y_{j-1} */
        const double *G = b + 12 * j;
        y = flexarm_v2_load(v + 2 * j) - flexarm_v2_load(G) * y[0] - flexarm_v2_load(G + 2) * y[1];
        flexarm_v2_store(z + 2 * j, y);
    }
    for (int j = 0; j < N; ++j) { /* t_j = S_j^-1 y_j: independent across j */
        const double *S = b + 12 * j + 4;
        const flexarm_v2 t = flexarm_v2_load(z + 2 * j);
        flexarm_v2_store(z + 2 * j, flexarm_v2_load(S) * t[0] + flexarm_v2_load(S + 2) * t[1]);
    }
    flexarm_v2 x = flexarm_v2_load(z + 2 * N - 2);
    for (int j = N - 2; j >= 0; --j) { /* x_j = t_j - H_j x_{j+1} */
        const double *H = b + 12 * j + 8;
        x = flexarm_v2_load(z + 2 * j) - flexarm_v2_load(H) * x[0] - flexarm_v2_load(H + 2) * x[1];
        flexarm_v2_store(z + 2 * j, x);
    }
}

/* x = M_bar_0^-1 v (length 2N+1): block solve for the flexible part, Schur complement for theta. */
static inline void flexarm_k_arrow_solve(const flexarm_cache *c, int N, const double *restrict v,
                                         double *restrict x)
{
    const int nq = 2 * N;
    /* g^T M_qq^-1 v_q = gw^T v_q: theta does not wait for the block solve */
    const double gv = flexarm_k_dot(nq, c->gw, v + 1);
    const double x0 = c->schur_inv * (v[0] - gv);
    flexarm_k_block_solve(c, N, v + 1, x + 1);
    x[0] = x0;
    for (int i = 0; i < nq; ++i) x[1 + i] -= c->gw[i] * x0;
}

/* The rank-two update (Appendix A, signed rank-one form of its first correction):
 *   M = M_bar_0 + s e1 e1^T + m d2 d2^T, d2 = L e1 + e_tip,   M^-1 v = x - alpha w1 - beta w2,
 * x = M_bar_0^-1 v, w1 = M_bar_0^-1 e1, w2 = M_bar_0^-1 d2 (cached). What depends on s and m only
 * (the denominators 1 + s g11 and 1 + m d2^T Gamma d2) is prepared first, with one division, so its latency
 * overlaps the solve for x; alpha and beta then take multiplications only. */
typedef struct flexarm_k_upd {
    double r1;     /* s / (1 + s g11) */
    double c1;     /* r1 g12 */
    double b_den;  /* m / (1 + m (g22 - c1 g12)) */
    int status;
} flexarm_k_upd;

static inline flexarm_k_upd flexarm_k_update_prep(const flexarm_cache *c, double s, double m)
{
    flexarm_k_upd u;
    const double den1 = 1.0 + s * c->g11;
    /* den2 den1 = den1 (1 + m g22) - m s g12^2: one reciprocal serves both */
    const double prod = den1 * (1.0 + m * c->g22) - m * s * c->g12 * c->g12;
    const double inv = 1.0 / (den1 * prod);
    u.r1 = s * prod * inv;
    u.c1 = u.r1 * c->g12;
    u.b_den = m * den1 * den1 * inv;
    u.status = (den1 > 0.0 && prod > 0.0) ? FLEXARM_OK
               : (isfinite(s) && isfinite(m)) ? FLEXARM_ERR_NOT_PD : FLEXARM_ERR_NONFINITE;
    return u;
}

static inline void flexarm_k_update_apply(const flexarm_cache *c, const flexarm_k_upd *u, double L, int tip,
                                          double x0, double xtip, double *alpha, double *beta)
{
    const double a = u->r1 * x0;
    const double r = L * (x0 - a * c->w1[0]) + (xtip - a * c->w1[tip]);
    const double b = u->b_den * r;
    *alpha = a - b * u->c1;
    *beta = b;
}

/* out = M^-1 v for a prepared update; O(N) (dense = 0) or the paper's dense M_bar_0^-1 path. */
static inline int flexarm_k_minv_prepped(const flexarm_arm *arm, int N, int dense, const flexarm_k_upd *u,
                                         const double *restrict v, double *restrict out)
{
    const flexarm_cache *c = &arm->cache;
    const int n = 2 * N + 1, nq = 2 * N, tip = n - 2;
    if (u->status != FLEXARM_OK) return u->status;
    double alpha, beta;
    if (dense) {
        double x[n];
        for (int i = 0; i < n; ++i) x[i] = flexarm_k_dot(n, c->ainv + i * n, v);
        flexarm_k_update_apply(c, u, arm->params.L, tip, x[0], x[tip], &alpha, &beta);
        for (int i = 0; i < n; ++i) out[i] = x[i] - alpha * c->w1[i] - beta * c->w2[i];
        return FLEXARM_OK;
    }
    /* theta by the Schur complement: g^T M_qq^-1 v_q = gw^T v_q, so it does not wait for the block solve */
    const double x0 = c->schur_inv * (v[0] - flexarm_k_dot(nq, c->gw, v + 1));
    double z[nq];
    flexarm_k_block_solve(c, N, v + 1, z);
    flexarm_k_update_apply(c, u, arm->params.L, tip, x0, z[tip - 1] - c->gw[tip - 1] * x0, &alpha, &beta);
    out[0] = x0 - alpha * c->w1[0] - beta * c->w2[0];
    for (int i = 0; i < nq; i += 2)
        flexarm_v2_store(out + 1 + i, flexarm_v2_load(z + i) - flexarm_v2_load(c->gw + i) * x0 -
                                          flexarm_v2_load(c->w1 + 1 + i) * alpha -
                                          flexarm_v2_load(c->w2 + 1 + i) * beta);
    return FLEXARM_OK;
}

/* out = M^-1 v with M = M_bar_0 + s e1 e1^T + m d2 d2^T. */
static inline int flexarm_k_minv(const flexarm_arm *arm, int N, int dense, double s, double m,
                                 const double *restrict v, double *restrict out)
{
    const flexarm_k_upd u = flexarm_k_update_prep(&arm->cache, s, m);
    return flexarm_k_minv_prepped(arm, N, dense, &u, v, out);
}

/* Generalized forces f = b tau - C(u, ud) ud - K (u + beta ud) and s = q^T D q, O(N) in one pass over the
 * nodes: C ud = [2 thd (Dq . qd), -thd^2 Dq] (Christoffel form; only m11 depends on q), K and D block
 * tridiagonal with the same 2x2 blocks at every node of the uniform mesh but the tip's diagonal (checked at
 * init), kept in registers as columns; each node's (displacement, rotation) pair is one two-lane vector.
 * f_lin (nullable) gets b tau - K (u + beta ud). */
static inline double flexarm_k_forces(const flexarm_arm *arm, int N, const double *restrict u,
                                      const double *restrict ud, double tau, double *restrict f,
                                      double *restrict f_lin)
{
    const flexarm_cache *c = &arm->cache;
    const double beta = arm->params.damping, thd = ud[0], thd2 = thd * thd;
    /* node-0 row: diagonal block (slots 4..7) and upper block U (8..11), row-major; the lower block is U^T.
     * Columns of [a b; c d] are (a, c) and (b, d); the columns of U^T are the rows of U. */
    const double *K0 = c->kb, *D0 = c->db;
    const flexarm_v2 kd0 = {K0[4], K0[6]}, kd1 = {K0[5], K0[7]}, ku0 = {K0[8], K0[10]}, ku1 = {K0[9], K0[11]};
    const flexarm_v2 kl0 = {K0[8], K0[9]}, kl1 = {K0[10], K0[11]};
    const flexarm_v2 dd0 = {D0[4], D0[6]}, dd1 = {D0[5], D0[7]}, du0 = {D0[8], D0[10]}, du1 = {D0[9], D0[11]};
    const flexarm_v2 dl0 = {D0[8], D0[9]}, dl1 = {D0[10], D0[11]};
    const flexarm_v2 zero = {0.0, 0.0};
    flexarm_v2 sacc = zero, racc = zero;
    flexarm_v2 wm = zero, qm = zero; /* node j-1: the clamp for j = 0 */
    flexarm_v2 q = flexarm_v2_load(u + 1), qd = flexarm_v2_load(ud + 1);
    flexarm_v2 w = q + beta * qd;
    for (int j = 0; j < N; ++j) {
        flexarm_v2 ku, dq, qp = zero, qdp = zero, wp = zero;
        if (j < N - 1) {
            qp = flexarm_v2_load(u + 3 + 2 * j);
            qdp = flexarm_v2_load(ud + 3 + 2 * j);
            wp = qp + beta * qdp;
            ku = kl0 * wm[0] + kl1 * wm[1] + kd0 * w[0] + kd1 * w[1] + ku0 * wp[0] + ku1 * wp[1];
            dq = dl0 * qm[0] + dl1 * qm[1] + dd0 * q[0] + dd1 * q[1] + du0 * qp[0] + du1 * qp[1];
        } else { /* the tip node: its own diagonal blocks, no upper neighbour */
            const double *KT = c->kb + 12 * j + 4, *DT = c->db + 12 * j + 4;
            const flexarm_v2 kt0 = {KT[0], KT[2]}, kt1 = {KT[1], KT[3]};
            const flexarm_v2 dt0 = {DT[0], DT[2]}, dt1 = {DT[1], DT[3]};
            ku = kl0 * wm[0] + kl1 * wm[1] + kt0 * w[0] + kt1 * w[1];
            dq = dl0 * qm[0] + dl1 * qm[1] + dt0 * q[0] + dt1 * q[1];
        }
        flexarm_v2_store(f + 1 + 2 * j, thd2 * dq - ku);
        if (f_lin) flexarm_v2_store(f_lin + 1 + 2 * j, -ku);
        sacc += q * dq;
        racc += qd * dq;
        wm = w, qm = q;
        w = wp, q = qp, qd = qdp;
    }
    const double dqd = racc[0] + racc[1];
    f[0] = tau - 2.0 * thd * dqd;
    if (f_lin) f_lin[0] = tau;
    return sacc[0] + sacc[1];
}

#endif /* FLEXARM_KERNELS_H */
