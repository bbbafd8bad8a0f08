/* Declarations of flexarm.h in the subset of C that cffi's cdef parses (keep in sync with flexarm.h). */
#define FLEXARM_OK 0
#define FLEXARM_ERR_ARG -1
#define FLEXARM_ERR_NOT_PD -2
#define FLEXARM_ERR_NONFINITE -3
#define FLEXARM_ERR_NOMEM -4
#define FLEXARM_ERR_MISMATCH -5
#define FLEXARM_ERR_SYS -6
#define FLEXARM_ERR_INTERRUPTED -7
#define FLEXARM_MINV_BANDED 0
#define FLEXARM_MINV_DENSE 1
#define FLEXARM_BAND 3

typedef struct flexarm_params { double L; double EI; double rho; double Ih; double m; double damping; } flexarm_params;
typedef struct flexarm_cache {
    int n; double m11_0; double *g; double *blk; double *kb; double *db; double *gw; double schur_inv; double schur;
    double *w1; double *w2; double g11; double g12; double g22; double *ainv; int sparse_diag;
} flexarm_cache;
struct flexarm_model;
typedef struct flexarm_arm {
    const struct flexarm_model *model; flexarm_params params; int minv_method; flexarm_cache cache; void *block;
} flexarm_arm;
typedef struct flexarm_ctrl {
    const flexarm_arm *arm; double m_nominal; double theta_ref; double eps; double *F; double *P; double *HK; double *GD; void *block;
} flexarm_ctrl;
typedef struct flexarm_model {
    int N; int n; int nx; const char *input_hash;
    void (*mass_matrix)(const flexarm_params *p, const double *u, double *M);
    void (*mass_matrix_bar0)(const flexarm_params *p, double *M);
    void (*stiffness_matrix)(const flexarm_params *p, double *K);
    void (*coriolis_matrix)(const flexarm_params *p, const double *u, const double *ud, double *C);
    void (*coriolis_vector)(const flexarm_params *p, const double *u, const double *ud, double *Cud);
    void (*energy)(const flexarm_params *p, const double *u, const double *ud, double *TV);
    void (*forcing)(const flexarm_params *p, const double *u, const double *ud, double tau, double *f);
    double (*rank_one_coeff)(const flexarm_params *p, const double *u);
    int (*minv_apply)(const flexarm_arm *arm, double s, double m, const double *v, double *out);
    int (*minv_apply_dense)(const flexarm_arm *arm, double s, double m, const double *v, double *out);
    int (*accel)(const flexarm_arm *arm, const double *u, const double *ud, double tau, double *udd);
    int (*state_derivative)(const flexarm_arm *arm, const double *x, double tau, double *xdot);
    int (*ctrl_step)(const flexarm_ctrl *c, const double *x, double *tau, double *parts);
    void (*tip)(const flexarm_params *p, const double *u, double *out);
} flexarm_model;

const flexarm_model *flexarm_model_get(int N);
int flexarm_arm_init(flexarm_arm *arm, const flexarm_model *model, const flexarm_params *p, int minv_method);
void flexarm_arm_free(flexarm_arm *arm);
int flexarm_minv_apply(const flexarm_arm *arm, const double *u, const double *v, double *out);
int flexarm_accel(const flexarm_arm *arm, const double *u, const double *ud, double tau, double *udd);
int flexarm_state_derivative(const flexarm_arm *arm, const double *x, double tau, double *xdot);
int flexarm_rk4_step(const flexarm_arm *arm, const double *x, double tau, double dt, double *x_out, double *work);
int flexarm_accel_batch(const flexarm_arm *arm, int K, const double *U, const double *UD, const double *tau, double *UDD);
int flexarm_state_derivative_batch(const flexarm_arm *arm, int K, const double *X, const double *tau, double *XDOT);
int flexarm_ctrl_init(flexarm_ctrl *c, const flexarm_arm *arm, double m_nominal, double theta_ref, double eps, const double *F, const double *P);
void flexarm_ctrl_free(flexarm_ctrl *c);
int flexarm_ctrl_step(const flexarm_ctrl *c, const double *x, double *tau, double *parts);
int flexarm_ctrl_step_batch(const flexarm_ctrl *c, int K, const double *X, double *tau, double *parts);

/* sim.h */
typedef struct flexarm_sim {
    const flexarm_arm *plant; const flexarm_ctrl *ctrl; double *map; double dt; int substeps; double tau_max;
    double t; double *x; double *xc; double *k; double tau; double parts[2]; int64_t samples; void *block;
} flexarm_sim;
int flexarm_sim_init(flexarm_sim *s, const flexarm_arm *plant, const flexarm_ctrl *ctrl, const double *map, double dt, int substeps, double tau_max, const double *x0);
void flexarm_sim_free(flexarm_sim *s);
int flexarm_sim_advance(flexarm_sim *s, double tau);
int flexarm_sim_sample(flexarm_sim *s);
int flexarm_sim_run(flexarm_sim *s, int64_t n_samples, int64_t record_every, int64_t capacity, double *T, double *X, double *TAU, double *PARTS, int64_t *n_recorded);
int flexarm_sim_record_state(const flexarm_sim *s, double *T, double *X, double *TAU, double *PARTS);
int flexarm_sim_rt_step(void *sim);
