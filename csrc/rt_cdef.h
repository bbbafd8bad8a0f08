/* rt_cdef.h: the public declarations of rt.h in the subset of C that cffi's ffi.cdef() parses.
 * Keep in step with rt.h. The status codes (FLEXARM_OK, FLEXARM_ERR_ARG, FLEXARM_ERR_SYS = -6,
 * FLEXARM_ERR_INTERRUPTED = -7) come with the declarations of flexarm.h and are not repeated here. */

#define FLEXARM_RT_MAX_PREFAULT_KIB 1024
#define FLEXARM_RT_MAX_PERIOD_NS 1000000000000

typedef int (*flexarm_rt_step_fn)(void *ctx);

typedef struct flexarm_rt_config {
    int64_t period_ns;      /* ns, control period, 0 < period_ns <= FLEXARM_RT_MAX_PERIOD_NS */
    int64_t n_periods;      /* number of planned periods (duration / period), >= 0 */
    int try_mlockall;       /* nonzero: attempt mlockall(MCL_CURRENT | MCL_FUTURE), undone at the end */
    int try_fifo;           /* nonzero: attempt SCHED_FIFO for the calling thread, previous policy restored */
    int fifo_priority;      /* SCHED_FIFO priority, 1..99 */
    int prefault_stack_kib; /* KiB of stack touched before the loop, 0..FLEXARM_RT_MAX_PREFAULT_KIB */
} flexarm_rt_config;

typedef struct flexarm_rt_stats {
    int64_t period_ns;         /* ns, copy of the configured period */
    int64_t periods_planned;   /* copy of the configured n_periods */
    int64_t periods_run;       /* periods whose step was executed */
    int64_t overruns;          /* planned periods skipped because the clock was already past their deadline */
    int64_t late_periods;      /* executed periods that ended after the next period's deadline */
    int64_t n_samples;         /* entries written to the sample buffers: min(periods_run, capacity) */
    int64_t max_latency_ns;    /* ns, largest wake-up latency over all executed periods */
    int64_t max_compute_ns;    /* ns, largest step compute time over all executed periods */
    int64_t start_ns;          /* ns, CLOCK_MONOTONIC read just before the loop */
    int64_t first_deadline_ns; /* ns, CLOCK_MONOTONIC, planned deadline of period 0: start_ns + period_ns */
    int64_t last_deadline_ns;  /* ns, CLOCK_MONOTONIC, planned deadline of the last executed period; 0 if none */
    int64_t end_ns;            /* ns, CLOCK_MONOTONIC read after the loop */
    int mlock_in_effect;       /* 1 when mlockall succeeded for this run */
    int mlock_errno;           /* errno of the failed mlockall, else 0 */
    int fifo_in_effect;        /* 1 when the loop ran under SCHED_FIFO */
    int fifo_errno;            /* error of the failed switch to SCHED_FIFO, else 0 */
    int fifo_priority;         /* SCHED_FIFO priority in effect, else 0 */
    int restore_errno;         /* error while restoring scheduling / memory locking / handlers, else 0 */
    int sys_errno;             /* error of the failed system call behind FLEXARM_ERR_SYS, else 0 */
    int step_status;           /* first nonzero status returned by the step, else 0 */
    int interrupted;           /* 1 when stopped by SIGINT/SIGTERM or flexarm_rt_request_stop() */
    int stop_signal;           /* signal number that stopped the loop, 0 otherwise */
} flexarm_rt_stats;

void flexarm_rt_config_init(flexarm_rt_config *cfg, int64_t period_ns, int64_t n_periods);
int flexarm_rt_run(const flexarm_rt_config *cfg, flexarm_rt_step_fn step, void *ctx, flexarm_rt_stats *stats,
                   int64_t *latency_ns, int64_t *compute_ns, int64_t capacity);
void flexarm_rt_request_stop(void);
int flexarm_rt_busy_step(void *ctx);
int64_t flexarm_rt_now_ns(void);
