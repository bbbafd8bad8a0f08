/* Declarations of bench.h in the subset of C that cffi's cdef parses (keep in sync with bench.h). */
#define FLEXARM_BENCH_MIN_BATCH_NS 2000

typedef struct flexarm_bench_timing {
    int64_t calls; int repeats; int batch; double min_batch_ns; int64_t warmup_calls;
    double *ns_per_call; double *batch_ns; int64_t sample_capacity; int64_t n_samples; int batch_used;
    double clock_resolution_ns; double clock_overhead_ns; double checksum;
} flexarm_bench_timing;

int flexarm_bench_state_derivative(const flexarm_arm *arm, int K, const double *X, const double *tau, flexarm_bench_timing *t);
int flexarm_bench_ctrl_step(const flexarm_ctrl *c, int K, const double *X, flexarm_bench_timing *t);
int flexarm_ctrl_lu_work_size(const flexarm_ctrl *c);
int flexarm_ctrl_lu_prepare(const flexarm_ctrl *c, double *work);
int flexarm_ctrl_step_lu(const flexarm_ctrl *c, const double *x, double *tau, double *parts, double *work);
int flexarm_ctrl_step_lu_prefactored(const flexarm_ctrl *c, const double *x, double *tau, double *parts, double *work);
int flexarm_ctrl_step_lu_batch(const flexarm_ctrl *c, int K, const double *X, double *tau, double *parts, double *work, int prefactored);
int flexarm_bench_ctrl_step_lu(const flexarm_ctrl *c, int K, const double *X, double *work, int prefactored, flexarm_bench_timing *t);
int flexarm_bench_sim_sample(flexarm_sim *s, int K, const double *X, flexarm_bench_timing *t);
int flexarm_bench_sim_run(flexarm_sim *s, const double *x0, int64_t n_samples, int repeats, double *ns_per_run);
