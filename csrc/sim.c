/* sim.c: zero-order-hold (or continuous) closed loop of a plant arm and the nonlinear controller, RK4. */
#include "sim.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int flexarm_sim_init(flexarm_sim *s, const flexarm_arm *plant, const flexarm_ctrl *ctrl, const double *map,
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

static int flexarm_sim_observe(const flexarm_sim *s, const double *xp, double *xc)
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
        const int status = flexarm_rk4_step(s->plant, s->x, s->tau, s->dt, s->x, s->k);
        if (status != FLEXARM_OK) return status;
        s->t += s->dt;
    }
    s->samples++;
    return FLEXARM_OK;
}

/* law at plant state xp: tau (saturated); a flexarm_stage_law for the continuous-control RK4 */
static int law(void *ctx, const double *xp, double *tau)
{
    flexarm_sim *s = (flexarm_sim *)ctx;
    flexarm_sim_observe(s, xp, s->xc);
    const int status = s->ctrl->arm->model->ctrl_step(s->ctrl, s->xc, tau, s->parts);
    if (status != FLEXARM_OK) return status;
    *tau = saturate(s, *tau);
    return FLEXARM_OK;
}

/* continuous control: the law at every RK4 stage; tau and parts of the sample are the first stage's */
static int continuous_step(flexarm_sim *s)
{
    double tau, p0[2];
    int status = law(s, s->x, &tau);
    if (status != FLEXARM_OK) return status;
    s->tau = tau;
    p0[0] = s->parts[0];
    p0[1] = s->parts[1];
    status = flexarm_rk4_step_law(s->plant, s->x, tau, law, s, s->dt, s->x, s->k);
    s->parts[0] = p0[0];
    s->parts[1] = p0[1];
    if (status != FLEXARM_OK) return status;
    s->t += s->dt;
    s->samples++;
    return FLEXARM_OK;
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
        const int take = (k % record_every == 0) && rec < capacity;
        if (take) {
            T[rec] = s->t;
            memcpy(X + rec * nx, s->x, sizeof(double) * (size_t)nx);
        }
        status = flexarm_sim_sample(s);
        if (take) { /* the torque held over this sample; NaN when the sample failed */
            TAU[rec] = status == FLEXARM_OK ? s->tau : NAN;
            PARTS[2 * rec] = status == FLEXARM_OK ? s->parts[0] : NAN;
            PARTS[2 * rec + 1] = status == FLEXARM_OK ? s->parts[1] : NAN;
            rec++;
        }
        if (status != FLEXARM_OK) break;
    }
    if (n_recorded) *n_recorded = rec;
    return status;
}

/* Store the current state as a row with no torque applied after it (NaN), e.g. the end of the horizon. */
int flexarm_sim_record_state(const flexarm_sim *s, double *T, double *X, double *TAU, double *PARTS)
{
    if (!s) return FLEXARM_ERR_ARG;
    T[0] = s->t;
    memcpy(X, s->x, sizeof(double) * (size_t)s->plant->model->nx);
    TAU[0] = PARTS[0] = PARTS[1] = NAN;
    return FLEXARM_OK;
}

int flexarm_sim_rt_step(void *sim)
{
    if (!sim) return FLEXARM_ERR_ARG;
    return flexarm_sim_sample((flexarm_sim *)sim);
}
