/* sim.c: zero-order-hold (or continuous) closed loop of a plant arm and the nonlinear controller, RK4. */
#include "sim.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int flexarm_sim_init(flexarm_sim *s, flexarm_arm *plant, const flexarm_ctrl *ctrl, const double *map,
                     double dt, int substeps, double tau_max, const double *x0)
{
    if (!s) return FLEXARM_ERR_ARG;
    memset(s, 0, sizeof(*s));
    if (!plant || !plant->model || !x0 || !(isfinite(dt) && dt > 0.0) || substeps < 0 || !(tau_max >= 0.0))
        return FLEXARM_ERR_ARG;
    if (substeps == 0 && !ctrl) return FLEXARM_ERR_ARG;
    const int np = plant->model->n, nxp = plant->model->nx;
    const int nc = ctrl ? ctrl->arm->model->n : 0, nxc = 2 * nc;
    if (ctrl && !map) return FLEXARM_ERR_ARG;
    if (ctrl && fabs(ctrl->arm->params.L - plant->params.L) > 1e-12 * plant->params.L) return FLEXARM_ERR_MISMATCH;
    const size_t count = (size_t)(nc * np + nxp + nxc + 5 * nxp);
    double *block = (double *)calloc(count ? count : 1, sizeof(double));
    if (!block) return FLEXARM_ERR_NOMEM;
    s->block = block;
    s->map = block;
    s->x = s->map + nc * np;
    s->xc = s->x + nxp;
    s->k = s->xc + nxc;
    if (ctrl) memcpy(s->map, map, sizeof(double) * (size_t)(nc * np));
    for (int i = 0; i < nxp; ++i) {
        if (!isfinite(x0[i])) {
            flexarm_sim_free(s);
            return FLEXARM_ERR_ARG;
        }
        s->x[i] = x0[i];
    }
    s->plant = plant;
    s->ctrl = ctrl;
    s->dt = dt;
    s->substeps = substeps;
    s->tau_max = tau_max;
    return FLEXARM_OK;
}

void flexarm_sim_free(flexarm_sim *s)
{
    if (!s) return;
    free(s->block);
    memset(s, 0, sizeof(*s));
}

int flexarm_sim_observe(const flexarm_sim *s, const double *xp, double *xc)
{
    if (!s->ctrl) return FLEXARM_ERR_ARG;
    const int np = s->plant->model->n, nc = s->ctrl->arm->model->n;
    for (int i = 0; i < nc; ++i) {
        const double *row = s->map + i * np;
        double a = 0.0, b = 0.0;
        for (int j = 0; j < np; ++j) {
            a += row[j] * xp[j];
            b += row[j] * xp[np + j];
        }
        xc[i] = a;
        xc[nc + i] = b;
    }
    return FLEXARM_OK;
}

static double saturate(const flexarm_sim *s, double tau)
{
    if (s->tau_max > 0.0 && isfinite(s->tau_max)) {
        if (tau > s->tau_max) return s->tau_max;
        if (tau < -s->tau_max) return -s->tau_max;
    }
    return tau;
}

int flexarm_sim_advance(flexarm_sim *s, double tau)
{
    if (!isfinite(tau)) return FLEXARM_ERR_NONFINITE;
    if (s->substeps == 0) return FLEXARM_ERR_ARG;
    s->tau = saturate(s, tau);
    for (int i = 0; i < s->substeps; ++i) {
        const int status = flexarm_rk4_step(s->plant, s->x, s->tau, s->dt, s->x);
        if (status != FLEXARM_OK) return status;
        s->t += s->dt;
    }
    s->samples++;
    return FLEXARM_OK;
}

/* law at plant state xp: tau (saturated) */
static int law(flexarm_sim *s, const double *xp, double *tau)
{
    flexarm_sim_observe(s, xp, s->xc);
    const int status = s->ctrl->arm->model->ctrl_step(s->ctrl, s->xc, tau, s->parts);
    if (status != FLEXARM_OK) return status;
    *tau = saturate(s, *tau);
    return FLEXARM_OK;
}

static int continuous_step(flexarm_sim *s)
{
    const flexarm_model *md = s->plant->model;
    const int nx = md->nx;
    const double dt = s->dt;
    double *k1 = s->k, *k2 = k1 + nx, *k3 = k2 + nx, *k4 = k3 + nx, *xs = k4 + nx;
    double tau, p0[2];
    int st;
    if ((st = law(s, s->x, &tau)) != FLEXARM_OK) return st;
    s->tau = tau;
    p0[0] = s->parts[0];
    p0[1] = s->parts[1];
    if ((st = md->state_derivative(s->plant, s->x, tau, k1)) != FLEXARM_OK) return st;
    for (int i = 0; i < nx; ++i) xs[i] = s->x[i] + 0.5 * dt * k1[i];
    if ((st = law(s, xs, &tau)) != FLEXARM_OK) return st;
    if ((st = md->state_derivative(s->plant, xs, tau, k2)) != FLEXARM_OK) return st;
    for (int i = 0; i < nx; ++i) xs[i] = s->x[i] + 0.5 * dt * k2[i];
    if ((st = law(s, xs, &tau)) != FLEXARM_OK) return st;
    if ((st = md->state_derivative(s->plant, xs, tau, k3)) != FLEXARM_OK) return st;
    for (int i = 0; i < nx; ++i) xs[i] = s->x[i] + dt * k3[i];
    if ((st = law(s, xs, &tau)) != FLEXARM_OK) return st;
    if ((st = md->state_derivative(s->plant, xs, tau, k4)) != FLEXARM_OK) return st;
    int finite = 1;
    for (int i = 0; i < nx; ++i) {
        s->x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        finite &= isfinite(s->x[i]);
    }
    s->parts[0] = p0[0];
    s->parts[1] = p0[1];
    s->t += dt;
    s->samples++;
    return finite ? FLEXARM_OK : FLEXARM_ERR_NONFINITE;
}

int flexarm_sim_sample(flexarm_sim *s)
{
    if (!s->ctrl) return FLEXARM_ERR_ARG;
    if (s->substeps == 0) return continuous_step(s);
    double tau;
    const int status = law(s, s->x, &tau);
    if (status != FLEXARM_OK) return status;
    return flexarm_sim_advance(s, tau);
}

int flexarm_sim_run(flexarm_sim *s, int64_t n_samples, int64_t record_every, int64_t capacity, double *T,
                    double *X, double *TAU, double *PARTS, int64_t *n_recorded)
{
    if (!s || !s->ctrl || n_samples < 0 || record_every < 1 || capacity < 0) return FLEXARM_ERR_ARG;
    const int nx = s->plant->model->nx;
    int64_t rec = 0;
    int status = FLEXARM_OK;
    for (int64_t k = 0; k < n_samples; ++k) {
        const double t = s->t;
        const int take = (k % record_every == 0) && rec < capacity;
        if (take) {
            T[rec] = t;
            memcpy(X + rec * nx, s->x, sizeof(double) * (size_t)nx);
        }
        status = flexarm_sim_sample(s);
        if (take) {
            TAU[rec] = s->tau;
            PARTS[2 * rec] = s->parts[0];
            PARTS[2 * rec + 1] = s->parts[1];
            rec++;
        }
        if (status != FLEXARM_OK) break;
    }
    if (n_recorded) *n_recorded = rec;
    return status;
}

int flexarm_sim_rt_step(void *sim)
{
    if (!sim) return FLEXARM_ERR_ARG;
    return flexarm_sim_sample((flexarm_sim *)sim);
}
