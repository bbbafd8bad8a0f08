/* model.c: per-parameter-set cache (arrow factorization of M_bar_0, update columns, dense inverse),
 * generic wrappers over the per-N descriptor, and the fixed-step RK4 integrator. */
#include "flexarm.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define BW FLEXARM_BAND
#define BWS (FLEXARM_BAND + 1)

static int params_valid(const flexarm_params *p)
{
    return p && isfinite(p->L) && p->L > 0.0 && isfinite(p->EI) && p->EI > 0.0 && isfinite(p->rho) &&
           p->rho > 0.0 && isfinite(p->Ih) && p->Ih >= 0.0 && isfinite(p->m) && p->m >= 0.0 &&
           isfinite(p->damping) && p->damping >= 0.0;
}

/* Banded Cholesky of the flexible block of M (rows/cols 1..n-1 of the n x n row-major Mfull). */
static int band_cholesky(int n, const double *Mfull, double *band)
{
    const int nq = n - 1;
    for (int i = 0; i < nq; ++i) {
        for (int k = BW; k >= 0; --k) {
            const int j = i - k; /* column */
            if (j < 0) {
                band[i * BWS + k] = 0.0;
                continue;
            }
            double acc = Mfull[(i + 1) * n + (j + 1)];
            for (int l = (i - BW > 0 ? i - BW : 0); l < j; ++l) acc -= band[i * BWS + (i - l)] * band[j * BWS + (j - l)];
            if (k == 0) {
                if (!(acc > 0.0)) return FLEXARM_ERR_NOT_PD;
                band[i * BWS] = sqrt(acc);
            } else {
                band[i * BWS + k] = acc / band[j * BWS];
            }
        }
    }
    return FLEXARM_OK;
}

/* Solve M_qq z = v with the banded factor while the diagonal holds Lchol_ii (not yet inverted). */
static void band_solve(int nq, const double *band, const double *v, double *z)
{
    for (int i = 0; i < nq; ++i) {
        double acc = v[i];
        for (int k = 1; k <= BW && i - k >= 0; ++k) acc -= band[i * BWS + k] * z[i - k];
        z[i] = acc / band[i * BWS];
    }
    for (int i = nq - 1; i >= 0; --i) {
        double acc = z[i];
        for (int k = 1; k <= BW && i + k < nq; ++k) acc -= band[(i + k) * BWS + k] * z[i + k];
        z[i] = acc / band[i * BWS];
    }
}

/* x = M_bar_0^-1 v by the arrow structure (init-time helper; the per-step path is generated). */
static void arrow_solve(const flexarm_cache *c, const double *v, double *x, double *scratch)
{
    const int nq = c->n - 1;
    band_solve(nq, c->band, v + 1, scratch);
    double gz = 0.0;
    for (int i = 0; i < nq; ++i) gz += c->g[i] * scratch[i];
    x[0] = c->schur_inv * (v[0] - gz);
    for (int i = 0; i < nq; ++i) x[i + 1] = scratch[i] - c->gw[i] * x[0];
}

static int build_cache(flexarm_arm *arm)
{
    const flexarm_model *md = arm->model;
    flexarm_cache *c = &arm->cache;
    const int n = md->n, nq = n - 1;
    double *M = (double *)malloc(sizeof(double) * (size_t)(n * n + 3 * n));
    if (!M) return FLEXARM_ERR_NOMEM;
    double *e = M + n * n, *scratch = e + n, *col = scratch + n;
    flexarm_params p0 = arm->params;
    p0.m = 0.0;
    md->mass_matrix_bar0(&p0, M);
    c->m11_0 = M[0];
    for (int i = 0; i < nq; ++i) c->g[i] = M[i + 1];
    int status = band_cholesky(n, M, c->band);
    if (status != FLEXARM_OK) goto done;
    band_solve(nq, c->band, c->g, c->gw);
    double ggw = 0.0;
    for (int i = 0; i < nq; ++i) ggw += c->g[i] * c->gw[i];
    const double schur = c->m11_0 - ggw;
    if (!(schur > 0.0)) {
        status = FLEXARM_ERR_NOT_PD;
        goto done;
    }
    c->schur_inv = 1.0 / schur;
    /* dense inverse, column by column */
    for (int j = 0; j < n; ++j) {
        memset(e, 0, sizeof(double) * (size_t)n);
        e[j] = 1.0;
        arrow_solve(c, e, col, scratch);
        for (int i = 0; i < n; ++i) c->ainv[i * n + j] = col[i];
    }
    const int tip = n - 2;
    for (int i = 0; i < n; ++i) {
        c->w1[i] = c->ainv[i * n];
        c->w2[i] = arm->params.L * c->ainv[i * n] + c->ainv[i * n + tip];
    }
    c->g11 = c->w1[0];
    c->g12 = c->w2[0];
    c->g22 = arm->params.L * c->w2[0] + c->w2[tip];
    /* the generated per-step solves multiply by the reciprocal of the diagonal */
    for (int i = 0; i < nq; ++i) c->band[i * BWS] = 1.0 / c->band[i * BWS];
done:
    free(M);
    return status;
}

int flexarm_arm_init(flexarm_arm *arm, const flexarm_model *model, const flexarm_params *p, int minv_method)
{
    if (!arm || !model) return FLEXARM_ERR_ARG;
    memset(arm, 0, sizeof(*arm));
    if (!params_valid(p)) return FLEXARM_ERR_ARG;
    if (minv_method != FLEXARM_MINV_BANDED && minv_method != FLEXARM_MINV_DENSE) return FLEXARM_ERR_ARG;
    const int n = model->n, nq = n - 1, nx = model->nx;
    const size_t count = (size_t)(nq + nq * BWS + nq + 2 * n + n * n + 6 * nx);
    double *block = (double *)calloc(count, sizeof(double));
    if (!block) return FLEXARM_ERR_NOMEM;
    arm->model = model;
    arm->params = *p;
    arm->minv_method = minv_method;
    arm->block = block;
    flexarm_cache *c = &arm->cache;
    c->n = n;
    c->g = block;
    c->band = c->g + nq;
    c->gw = c->band + nq * BWS;
    c->w1 = c->gw + nq;
    c->w2 = c->w1 + n;
    c->ainv = c->w2 + n;
    arm->work = c->ainv + n * n;
    const int status = build_cache(arm);
    if (status != FLEXARM_OK) flexarm_arm_free(arm);
    return status;
}

void flexarm_arm_free(flexarm_arm *arm)
{
    if (!arm) return;
    free(arm->block);
    memset(arm, 0, sizeof(*arm));
}

int flexarm_arm_set_params(flexarm_arm *arm, const flexarm_params *p)
{
    if (!arm || !arm->model) return FLEXARM_ERR_ARG;
    if (!params_valid(p)) return FLEXARM_ERR_ARG;
    arm->params = *p;
    return build_cache(arm);
}

int flexarm_minv_apply(const flexarm_arm *arm, const double *u, const double *v, double *out)
{
    const flexarm_model *md = arm->model;
    const double s = md->rank_one_coeff(&arm->params, u);
    if (arm->minv_method == FLEXARM_MINV_DENSE) return md->minv_apply_dense(arm, s, arm->params.m, v, out);
    return md->minv_apply(arm, s, arm->params.m, v, out);
}

int flexarm_accel(const flexarm_arm *arm, const double *u, const double *ud, double tau, double *udd)
{
    return arm->model->accel(arm, u, ud, tau, udd);
}

int flexarm_state_derivative(const flexarm_arm *arm, const double *x, double tau, double *xdot)
{
    return arm->model->state_derivative(arm, x, tau, xdot);
}

int flexarm_rk4_step(flexarm_arm *arm, const double *x, double tau, double dt, double *x_out)
{
    const flexarm_model *md = arm->model;
    const int nx = md->nx;
    double *k1 = arm->work, *k2 = k1 + nx, *k3 = k2 + nx, *k4 = k3 + nx, *xs = k4 + nx;
    int status;
    if ((status = md->state_derivative(arm, x, tau, k1)) != FLEXARM_OK) return status;
    for (int i = 0; i < nx; ++i) xs[i] = x[i] + 0.5 * dt * k1[i];
    if ((status = md->state_derivative(arm, xs, tau, k2)) != FLEXARM_OK) return status;
    for (int i = 0; i < nx; ++i) xs[i] = x[i] + 0.5 * dt * k2[i];
    if ((status = md->state_derivative(arm, xs, tau, k3)) != FLEXARM_OK) return status;
    for (int i = 0; i < nx; ++i) xs[i] = x[i] + dt * k3[i];
    if ((status = md->state_derivative(arm, xs, tau, k4)) != FLEXARM_OK) return status;
    const double h6 = dt / 6.0;
    int finite = 1;
    for (int i = 0; i < nx; ++i) {
        x_out[i] = x[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        finite &= isfinite(x_out[i]);
    }
    return finite ? FLEXARM_OK : FLEXARM_ERR_NONFINITE;
}

int flexarm_accel_batch(const flexarm_arm *arm, int K, const double *U, const double *UD, const double *tau,
                        double *UDD)
{
    const int n = arm->model->n;
    int first = FLEXARM_OK;
    for (int k = 0; k < K; ++k) {
        const int s = arm->model->accel(arm, U + (size_t)k * n, UD + (size_t)k * n, tau[k], UDD + (size_t)k * n);
        if (s != FLEXARM_OK && first == FLEXARM_OK) first = s;
    }
    return first;
}

int flexarm_state_derivative_batch(const flexarm_arm *arm, int K, const double *X, const double *tau,
                                   double *XDOT)
{
    const int nx = arm->model->nx;
    int first = FLEXARM_OK;
    for (int k = 0; k < K; ++k) {
        const int s = arm->model->state_derivative(arm, X + (size_t)k * nx, tau[k], XDOT + (size_t)k * nx);
        if (s != FLEXARM_OK && first == FLEXARM_OK) first = s;
    }
    return first;
}

/* ---- controller -------------------------------------------------------------------------------- */
int flexarm_ctrl_init(flexarm_ctrl *c, const flexarm_arm *arm, double m_nominal, double theta_ref, double eps,
                      const double *F, const double *P)
{
    if (!c || !arm || !arm->model || !F || !P) return FLEXARM_ERR_ARG;
    memset(c, 0, sizeof(*c));
    if (!(isfinite(m_nominal) && m_nominal >= 0.0) || !isfinite(theta_ref) || !(isfinite(eps) && eps > 0.0))
        return FLEXARM_ERR_ARG;
    const int nx = arm->model->nx;
    double *block = (double *)malloc(sizeof(double) * (size_t)(nx + nx * nx));
    if (!block) return FLEXARM_ERR_NOMEM;
    for (int i = 0; i < nx + nx * nx; ++i) {
        const double v = i < nx ? F[i] : P[i - nx];
        if (!isfinite(v)) {
            free(block);
            return FLEXARM_ERR_ARG;
        }
    }
    memcpy(block, F, sizeof(double) * (size_t)nx);
    memcpy(block + nx, P, sizeof(double) * (size_t)(nx * nx));
    c->arm = arm;
    c->m_nominal = m_nominal;
    c->theta_ref = theta_ref;
    c->eps = eps;
    c->F = block;
    c->P = block + nx;
    c->block = block;
    return FLEXARM_OK;
}

void flexarm_ctrl_free(flexarm_ctrl *c)
{
    if (!c) return;
    free(c->block);
    memset(c, 0, sizeof(*c));
}

int flexarm_ctrl_step(const flexarm_ctrl *c, const double *x, double *tau, double *parts)
{
    return c->arm->model->ctrl_step(c, x, tau, parts);
}

int flexarm_ctrl_step_batch(const flexarm_ctrl *c, int K, const double *X, double *tau, double *parts)
{
    const int nx = c->arm->model->nx;
    int first = FLEXARM_OK;
    for (int k = 0; k < K; ++k) {
        const int s = c->arm->model->ctrl_step(c, X + (size_t)k * nx, tau + k, parts ? parts + 2 * k : NULL);
        if (s != FLEXARM_OK && first == FLEXARM_OK) first = s;
    }
    return first;
}
