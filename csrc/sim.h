/* sim.h: closed-loop simulation of a plant arm under the nonlinear controller (or an external torque). */
#ifndef FLEXARM_SIM_H
#define FLEXARM_SIM_H

#include "flexarm.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Configuration (set at init) and state of one closed-loop run. Not shared between threads. */
typedef struct flexarm_sim {
    const flexarm_arm *plant;  /* plant model (borrowed), its own N, payload and damping */
    const flexarm_ctrl *ctrl;  /* the law (borrowed); NULL: torque given by flexarm_sim_advance only */
    double *map;               /* n_c x n_p, row-major: u_ctrl = map u_plant, ud_ctrl = map ud_plant */
    double dt;                 /* s, RK4 step of the plant */
    int substeps;              /* RK4 steps per control period (zero-order hold); 0: continuous control,
                                  the law evaluated at every RK4 stage and one sample = one RK4 step */
    double tau_max;            /* N m, |tau| saturation; 0 or inf: none */
    double t;                  /* s, time of x */
    double *x;                 /* plant state, nx_p */
    double *xc;                /* controller state, nx_c (scratch) */
    double *k;                 /* 5 nx_p scratch for the continuous-control RK4 */
    double tau;                /* N m, torque applied over the last sample (first RK4 stage if continuous) */
    double parts[2];           /* [F e, p_eps] of the last law evaluation */
    int64_t samples;           /* samples done */
    void *block;               /* owned allocation */
} flexarm_sim;

int flexarm_sim_init(flexarm_sim *s, const flexarm_arm *plant, const flexarm_ctrl *ctrl, const double *map,
                     double dt, int substeps, double tau_max, const double *x0);
void flexarm_sim_free(flexarm_sim *s);
/* One sample with the given torque held (saturated): substeps RK4 steps. */
int flexarm_sim_advance(flexarm_sim *s, double tau);
/* One sample under the law: read the state, compute tau, hold it (or continuous control). */
int flexarm_sim_sample(flexarm_sim *s);
/* n_samples samples; every record_every-th sample start is stored (t, x, tau, parts), starting with the first.
 * Arrays hold capacity rows; *n_recorded counts rows written. Returns the first non-OK status (the run stops
 * there; the rows so far are valid, the failed sample's torque is NaN). */
int flexarm_sim_run(flexarm_sim *s, int64_t n_samples, int64_t record_every, int64_t capacity, double *T,
                    double *X, double *TAU, double *PARTS, int64_t *n_recorded);

/* The current state as one row (T, X: nx, TAU and PARTS: NaN, no torque applied after it). */
int flexarm_sim_record_state(const flexarm_sim *s, double *T, double *X, double *TAU, double *PARTS);
/* flexarm_sim_sample with a void * context: the step of the real-time loop (csrc/rt.h). */
int flexarm_sim_rt_step(void *sim);

#ifdef __cplusplus
}
#endif
#endif /* FLEXARM_SIM_H */
