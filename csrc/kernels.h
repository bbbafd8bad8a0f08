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

/* a . b with four partial sums: a short dependency chain instead of one of length n */
static inline double flexarm_k_dot(int n, const double *restrict a, const double *restrict b)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    int i = 0;
    for (; i + 4 <= n; i += 4) {
        s0 += a[i] * b[i];
        s1 += a[i + 1] * b[i + 1];
        s2 += a[i + 2] * b[i + 2];
        s3 += a[i + 3] * b[i + 3];
    }
    for (; i < n; ++i) s0 += a[i] * b[i];
    return (s0 + s1) + (s2 + s3);
}

/* ku = K_qq (q + beta qd), dq = D q for the flexible block, by 2x2 node blocks (every output row is an
 * independent sum: no dependency chain through memory); inputs are u, ud of length 2N+1. */
static inline void flexarm_k_band(const flexarm_cache *c, int N, double beta, const double *restrict u,
                                  const double *restrict ud, double *restrict ku, double *restrict dq)
{
    const double *restrict q = u + 1, *restrict qd = ud + 1;
    for (int j = 0; j < N; ++j) {
        const int jm = j > 0 ? j - 1 : 0, jp = j < N - 1 ? j + 1 : N - 1; /* edge blocks are zero */
        const double *restrict K = c->kb + 12 * j, *restrict D = c->db + 12 * j;
        const double qm0 = q[2 * jm], qm1 = q[2 * jm + 1], q0 = q[2 * j], q1 = q[2 * j + 1];
        const double qp0 = q[2 * jp], qp1 = q[2 * jp + 1];
        const double wm0 = qm0 + beta * qd[2 * jm], wm1 = qm1 + beta * qd[2 * jm + 1];
        const double w0 = q0 + beta * qd[2 * j], w1 = q1 + beta * qd[2 * j + 1];
        const double wp0 = qp0 + beta * qd[2 * jp], wp1 = qp1 + beta * qd[2 * jp + 1];
        ku[2 * j] = K[0] * wm0 + K[1] * wm1 + K[4] * w0 + K[5] * w1 + K[8] * wp0 + K[9] * wp1;
        ku[2 * j + 1] = K[2] * wm0 + K[3] * wm1 + K[6] * w0 + K[7] * w1 + K[10] * wp0 + K[11] * wp1;
        dq[2 * j] = D[0] * qm0 + D[1] * qm1 + D[4] * q0 + D[5] * q1 + D[8] * qp0 + D[9] * qp1;
        dq[2 * j + 1] = D[2] * qm0 + D[3] * qm1 + D[6] * q0 + D[7] * q1 + D[10] * qp0 + D[11] * qp1;
    }
}

/* z = M_qq^-1 v (v, z of length 2N) by the cached block LDU factors: two sweeps over the N nodes. */
static inline void flexarm_k_block_solve(const flexarm_cache *c, int N, const double *restrict v,
                                         double *restrict z)
{
    const double *restrict b = c->blk;
    double y0 = v[0], y1 = v[1];
    z[0] = y0;
    z[1] = y1;
    for (int j = 1; j < N; ++j) { /* y_j = v_j - G_j y_{j-1} */
        const double *G = b + 12 * j;
        const double a0 = v[2 * j] - G[0] * y0 - G[1] * y1;
        const double a1 = v[2 * j + 1] - G[2] * y0 - G[3] * y1;
        z[2 * j] = y0 = a0;
        z[2 * j + 1] = y1 = a1;
    }
    for (int j = 0; j < N; ++j) { /* t_j = S_j^-1 y_j: independent across j */
        const double *S = b + 12 * j + 4;
        const double a0 = S[0] * z[2 * j] + S[1] * z[2 * j + 1];
        const double a1 = S[2] * z[2 * j] + S[3] * z[2 * j + 1];
        z[2 * j] = a0;
        z[2 * j + 1] = a1;
    }
    for (int j = N - 2; j >= 0; --j) { /* x_j = t_j - H_j x_{j+1} */
        const double *H = b + 12 * j + 8;
        const double a0 = z[2 * j] - H[0] * z[2 * j + 2] - H[1] * z[2 * j + 3];
        const double a1 = z[2 * j + 1] - H[2] * z[2 * j + 2] - H[3] * z[2 * j + 3];
        z[2 * j] = a0;
        z[2 * j + 1] = a1;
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

/* Coefficients of M^-1 v = x - alpha w1 - beta w2 where x = M_bar_0^-1 v and
 * M = M_bar_0 + s e1 e1^T + m d2 d2^T, d2 = L e1 + e_tip (Appendix A, signed rank-one form). */
static inline int flexarm_k_update(const flexarm_cache *c, double L, int tip, double s, double m, double x0,
                                   double xtip, double *alpha, double *beta)
{
    const double den1 = 1.0 + s * c->g11;
    if (!(den1 > 0.0)) return isfinite(s) ? FLEXARM_ERR_NOT_PD : FLEXARM_ERR_NONFINITE;
    const double r1 = s / den1;
    const double a = r1 * x0;
    const double c1 = r1 * c->g12;
    const double den2 = 1.0 + m * (c->g22 - c1 * c->g12);
    if (!(den2 > 0.0)) return isfinite(m) ? FLEXARM_ERR_NOT_PD : FLEXARM_ERR_NONFINITE;
    const double r = L * (x0 - a * c->w1[0]) + (xtip - a * c->w1[tip]);
    const double b = m * r / den2;
    *alpha = a - b * c1;
    *beta = b;
    return FLEXARM_OK;
}

/* out = M^-1 v with M = M_bar_0 + s e1 e1^T + m d2 d2^T; O(N) (dense = 0) or the paper's dense path. */
static inline int flexarm_k_minv(const flexarm_arm *arm, int N, int dense, double s, double m,
                                 const double *restrict v, double *restrict out)
{
    const flexarm_cache *c = &arm->cache;
    const int n = 2 * N + 1, tip = n - 2;
    double x[n];
    if (dense) {
        for (int i = 0; i < n; ++i) {
            x[i] = flexarm_k_dot(n, c->ainv + i * n, v);
        }
    } else {
        flexarm_k_arrow_solve(c, N, v, x);
    }
    double alpha, beta;
    const int status = flexarm_k_update(c, arm->params.L, tip, s, m, x[0], x[tip], &alpha, &beta);
    if (status != FLEXARM_OK) return status;
    for (int i = 0; i < n; ++i) out[i] = x[i] - alpha * c->w1[i] - beta * c->w2[i];
    return FLEXARM_OK;
}

/* Generalized forces f = b tau - C(u, ud) ud - K (u + beta ud) and s = q^T D q, from the banded pieces:
 * C ud = [2 thd (Dq . qd), -thd^2 Dq] (Christoffel form; only m11 depends on q). f_lin (nullable) gets
 * the same without the Coriolis/centrifugal term. */
static inline double flexarm_k_forces(const flexarm_arm *arm, int N, const double *restrict u,
                                      const double *restrict ud, double tau, double *restrict f,
                                      double *restrict f_lin)
{
    const int nq = 2 * N;
    double ku[nq], dq[nq];
    flexarm_k_band(&arm->cache, N, arm->params.damping, u, ud, ku, dq);
    const double s = flexarm_k_dot(nq, u + 1, dq), dqd = flexarm_k_dot(nq, ud + 1, dq);
    const double thd = ud[0];
    f[0] = tau - 2.0 * thd * dqd;
    for (int i = 0; i < nq; ++i) f[1 + i] = thd * thd * dq[i] - ku[i];
    if (f_lin) {
        f_lin[0] = tau;
        for (int i = 0; i < nq; ++i) f_lin[1 + i] = -ku[i];
    }
    return s;
}

#endif /* FLEXARM_KERNELS_H */
