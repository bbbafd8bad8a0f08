"""Benchmarks of the compiled kernels against their baselines, timed inside C (``flexarm bench``).

What is measured (every C figure is timed in C with CLOCK_MONOTONIC over many calls that cycle through K
precomputed states, see csrc/bench.h):

* controller step: the generated law (24)/(26) with the rank-two update, against (a) the NumPy reference
  :func:`flexarm.reference.reference_controller_torque` (timed per call from Python) and (b) the same law in C
  with a dense LU factorization of M(u) every step (``flexarm_ctrl_step_lu``: M(u) and M0 both factored in
  the call; ``..._prefactored``: M0's LU computed once);
* plant right-hand side ``state_derivative``: the O(N) banded path against (c) the paper's dense
  M_bar_0^-1 path (``Arm(..., minv="dense")``), and the NumPy reference model;
* one closed-loop sample (law + RK4 substeps) and a whole seed scenario run, as x real time;
* optionally (``--derive``) the SymPy derivation and C emission time per N.

Before anything is timed, every baseline is checked to give the kernel's torque (or xdot) at the same
states to rtol 1e-9; a disagreement raises :class:`BenchError`. Figures are reported, never asserted: the
targets are printed next to them.
"""

import json
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np

from . import _compile
from .control import NonlinearController
from .model import Arm
from .params import ArmParams

SCHEMA = "flexarm.bench/1"
CHECK_RTOL = 1e-9

#: The seed scenario: 5 s, plant N=6, controller N=2, RK4 dt = 1e-4 s, zero-order hold of 1 ms.
SEED_SCENARIO = dict(t_final_s=5.0, plant_N=6, ctrl_N=2, dt_s=1e-4, control_period_s=1e-3, payload_kg=0.1,
                     theta_ref_rad=math.pi / 2)

#: Targets, printed next to the figures (not assertions).
TARGETS = dict(ctrl_step_N2_ns=50.0, plant_rhs_N6_ns=60.0, plant_rhs_growth_exponent_max=1.15,
               seed_realtime_x_min=400.0)

DEFAULT_CTRL_NS = (1, 2, 4, 8)
DEFAULT_PLANT_NS = (2, 6, 12, 24, 48)
DEFAULT_DERIVE_NS = (1, 2, 6, 12, 24, 50)


class BenchError(RuntimeError):
    """A baseline disagrees with the kernel (or a kernel failed): the benchmark stops."""


# ---- helpers ----------------------------------------------------------------------------------------------
def _log_default(msg):
    print(msg, flush=True)


def _settings(quick, repeats):
    """Time budgets: C figures per repeat, NumPy per repeat, states per kernel."""
    if quick:
        return dict(states=16, c_budget_s=0.002, py_budget_s=0.004, py_min_calls=2,
                    scenario_repeats=min(2, repeats), simulate_repeats=1, max_samples=20000)
    return dict(states=64, c_budget_s=0.05, py_budget_s=0.15, py_min_calls=5, scenario_repeats=repeats,
                simulate_repeats=min(3, repeats), max_samples=200000)


def _load(N, log):
    """(ffi, lib) for N; says so when N is derived and compiled on first use."""
    if N not in _compile._loaded and N not in _builtin_ns():
        log(f"N={N}: not built in; deriving and compiling its kernels on first use (about 10-30 s) ...")
        t0 = time.perf_counter()
        out = _compile.load(N, log=log)
        log(f"N={N}: kernels ready after {time.perf_counter() - t0:.1f} s")
        return out
    return _compile.load(N)


_BUILTIN = None


def _builtin_ns():
    global _BUILTIN
    if _BUILTIN is None:
        _BUILTIN = set(_compile.builtin_ns())
    return _BUILTIN


def _params(payload=0.1):
    return ArmParams.paper(m=payload)


def _random_states(rng, n, K, q_scale=0.02, qd_scale=0.2):
    """K states [u, ud]: theta in [0, pi], small flexible coordinates, thetadot of order 1 rad/s."""
    X = np.empty((K, 2 * n))
    X[:, 0] = rng.uniform(0.0, math.pi, K)
    X[:, 1:n] = q_scale * rng.standard_normal((K, n - 1))
    X[:, n] = rng.uniform(-2.0, 2.0, K)
    X[:, n + 1:] = qd_scale * rng.standard_normal((K, n - 1))
    return np.ascontiguousarray(X)


def _trajectory_states(plant, ctrl, K, t_final=2.0, x0=None):
    """K plant states spread over a closed-loop run of ``plant`` under ``ctrl`` from rest (the states the
    law meets in use: the transient of the step to theta_ref and the settling). The RK4 step is the seed's
    1e-4 s, shortened when the plant's highest mode needs it."""
    from .sim import simulate
    period = SEED_SCENARIO["control_period_s"]
    w_max = float(plant.natural_frequencies()[-1])
    sub = max(int(round(period / SEED_SCENARIO["dt_s"])), int(math.ceil(period * w_max / 1.5)))
    r = simulate(plant, ctrl, t_final, control_period=period, dt=period / sub, x0=x0, progress=False)
    idx = np.unique(np.linspace(0, r.x.shape[0] - 1, K).round().astype(int))
    X = r.x[idx]
    if X.shape[0] < K:
        X = np.resize(X, (K, X.shape[1]))
    return np.ascontiguousarray(X)


def _stats(ns, samples, batch, calls):
    ns = np.asarray(ns, dtype=float)
    samples = np.asarray(samples, dtype=float)
    q1, med, q3 = np.percentile(ns, [25, 50, 75])
    out = dict(ns_per_call_median=float(med), ns_per_call_min=float(ns.min()), ns_per_call_max=float(ns.max()),
               ns_per_call_q1=float(q1), ns_per_call_q3=float(q3), ns_per_call_iqr=float(q3 - q1),
               ns_per_call_p50=float(np.percentile(samples, 50)) if samples.size else float(med),
               ns_per_call_p99=float(np.percentile(samples, 99)) if samples.size else float(ns.max()),
               p99_basis="per call" if batch == 1 else f"per-call mean of batches of {batch} calls",
               batch_calls=int(batch), calls_per_repeat=int(calls), repeats=int(ns.size),
               n_samples=int(samples.size), ns_per_call_repeats=[float(v) for v in ns])
    return out


class _Clock:
    """Clock figures reported by the C timings (the last seen)."""
    resolution_ns = None
    overhead_ns = None


def _c_time(ffi, fn, args, repeats, cfg):
    """Time a flexarm_bench_* function: a calibration pass chooses the calls per repeat for the budget."""
    buf = ffi.from_buffer

    def run(calls, reps, cap):
        T = ffi.new("flexarm_bench_timing *")
        ns = np.zeros(reps)
        bs = np.zeros(max(cap, 1))
        T.calls, T.repeats, T.batch, T.min_batch_ns, T.warmup_calls = calls, reps, 0, 0.0, 0
        T.ns_per_call = buf("double[]", ns)
        T.batch_ns = buf("double[]", bs)
        T.sample_capacity = cap
        status = fn(*args, T)
        if status != 0:
            raise BenchError(f"{getattr(fn, '__name__', 'timing')} failed: "
                             f"{_compile.STATUS.get(status, 'status')} (status {status})")
        _Clock.resolution_ns, _Clock.overhead_ns = float(T.clock_resolution_ns), float(T.clock_overhead_ns)
        return ns, bs[:T.n_samples].copy(), int(T.batch_used)

    ns0, _, _ = run(256, 1, 0)                      # warm-up and first estimate
    est = max(float(ns0[0]), 1.0)
    calls = int(min(max(cfg["c_budget_s"] * 1e9 / est, 64), 1e8))
    ns, samples, batch = run(calls, repeats, int(min(cfg["max_samples"], repeats * calls)))
    return _stats(ns, samples, batch, calls)


def _py_time(fn, states, repeats, cfg):
    """Per-call perf_counter_ns timing of a Python callable over the states (cycled)."""
    per_repeat, samples = [], []
    K = len(states)
    k = 0
    fn(states[0])                                   # warm-up
    budget_ns = cfg["py_budget_s"] * 1e9
    for _ in range(repeats):
        spent, calls = 0, 0
        while calls < cfg["py_min_calls"] or spent < budget_ns:
            x = states[k]
            t0 = time.perf_counter_ns()
            fn(x)
            dt = time.perf_counter_ns() - t0
            samples.append(dt)
            spent += dt
            calls += 1
            k = (k + 1) % K
        per_repeat.append(spent / calls)
    return _stats(per_repeat, samples, 1, calls)


def _check_agree(what, N, kernel, other, scale=None, rtol=CHECK_RTOL):
    """Largest relative difference; BenchError when a row differs from the kernel's by more than rtol.

    Differences are relative to the largest magnitude in the set (over all rows; ``scale`` gives per-row
    magnitudes, default the rows' largest |entry|): rtol with an absolute floor of rtol times the largest
    entry, the convention of the model tests. States near rest have tiny torques and are compared at the
    scale of the run, not at their own.
    """
    kernel = np.asarray(kernel, dtype=float)
    if kernel.ndim == 1:
        kernel = kernel[:, None]
    other = np.asarray(other, dtype=float).reshape(kernel.shape)
    if scale is None:
        scale = np.max(np.abs(kernel), axis=1)
    scale = max(float(np.max(scale)), np.finfo(float).tiny)
    err = np.max(np.abs(other - kernel), axis=1) / scale
    if not np.all(np.isfinite(err)) or np.any(err > rtol):
        k = int(np.nanargmax(np.where(np.isfinite(err), err, np.inf)))
        raise BenchError(f"{what} (N={N}) disagrees with the kernel at state {k}: relative difference "
                         f"{err[k]:.3g} > {rtol:g} (kernel {kernel[k][:4]}, baseline {other[k][:4]}); "
                         "the benchmark stops here")
    return float(err.max())


def _ptr(ffi, a):
    return ffi.from_buffer("double[]", a)


# ---- the dense-LU controller step (Python access, used by the bench and the tests) ---------------------------
def lu_torques(controller, X, prefactored=False):
    """tau, parts = the dense-LU C step of the law at the controller states X (K, nx).

    ``prefactored`` uses an LU of M0 computed once (``flexarm_ctrl_lu_prepare``) instead of per call.
    """
    ffi, lib = controller._ffi, controller._lib
    X = np.ascontiguousarray(np.atleast_2d(np.asarray(X, dtype=float)))
    if X.shape[1] != controller.nx:
        raise ValueError(f"X must have shape (K, {controller.nx}), got {X.shape}")
    work = np.zeros(lib.flexarm_ctrl_lu_work_size(controller._ctrl))
    if prefactored:
        _compile.check("flexarm_ctrl_lu_prepare", lib.flexarm_ctrl_lu_prepare(controller._ctrl, _ptr(ffi, work)))
    tau = np.empty(X.shape[0])
    parts = np.empty((X.shape[0], 2))
    _compile.check("flexarm_ctrl_step_lu_batch", lib.flexarm_ctrl_step_lu_batch(
        controller._ctrl, X.shape[0], _ptr(ffi, X), _ptr(ffi, tau), _ptr(ffi, parts), _ptr(ffi, work),
        1 if prefactored else 0))
    return tau, parts


def _reference_arm(arm):
    from .reference import ReferenceArm
    p = arm.params
    return ReferenceArm(arm.N, p.L, p.EI, p.rho, p.Ih, p.m, p.damping)


# ---- sections ---------------------------------------------------------------------------------------------
def bench_controller(N, repeats, cfg, log=_log_default):
    """Controller step of N elements: kernel, dense LU (two variants), NumPy reference."""
    from .reference import reference_controller_torque
    ffi, lib = _load(N, log)
    arm = Arm(N, _params(SEED_SCENARIO["payload_kg"]))
    ctrl = NonlinearController(arm, theta_ref=SEED_SCENARIO["theta_ref_rad"])
    K = cfg["states"]
    X = _trajectory_states(arm, ctrl, K)
    tau_k = np.empty(K)
    parts_k = np.empty((K, 2))
    _compile.check("ctrl_step_batch", lib.flexarm_ctrl_step_batch(ctrl._ctrl, K, _ptr(ffi, X), _ptr(ffi, tau_k),
                                                                  _ptr(ffi, parts_k)))
    scale = np.max(np.abs(np.column_stack([tau_k, parts_k])), axis=1)
    checks = {}
    for pre in (False, True):
        tau_lu, _ = lu_torques(ctrl, X, prefactored=pre)
        name = "dense_lu_prefactored" if pre else "dense_lu"
        checks[name] = _check_agree(f"dense-LU controller step ({name})", N, tau_k[:, None], tau_lu[:, None], scale)
    ref = _reference_arm(arm)
    K_np = min(K, 16 if N <= 4 else 8)

    def np_step(x):
        return reference_controller_torque(ref, ctrl.nominal_payload, ctrl.F, ctrl.P, ctrl.theta_ref, ctrl.eps, x)

    tau_np = np.array([np_step(X[k])[0] for k in range(K_np)])
    checks["numpy_reference"] = _check_agree("NumPy reference controller step", N, tau_k[:K_np, None],
                                             tau_np[:, None], scale[:K_np])
    work = np.zeros(lib.flexarm_ctrl_lu_work_size(ctrl._ctrl))
    _compile.check("flexarm_ctrl_lu_prepare", lib.flexarm_ctrl_lu_prepare(ctrl._ctrl, _ptr(ffi, work)))
    Xp = _ptr(ffi, X)
    res = dict(N=N, n=arm.n, nx=arm.nx, states=K,
               states_from="closed-loop run of the controller's own model from rest to theta_ref, 2 s")
    res["kernel"] = _c_time(ffi, lib.flexarm_bench_ctrl_step, (ctrl._ctrl, K, Xp), repeats, cfg)
    res["dense_lu"] = _c_time(ffi, lib.flexarm_bench_ctrl_step_lu, (ctrl._ctrl, K, Xp, _ptr(ffi, work), 0),
                              repeats, cfg)
    _compile.check("flexarm_ctrl_lu_prepare", lib.flexarm_ctrl_lu_prepare(ctrl._ctrl, _ptr(ffi, work)))
    res["dense_lu_prefactored"] = _c_time(ffi, lib.flexarm_bench_ctrl_step_lu,
                                          (ctrl._ctrl, K, Xp, _ptr(ffi, work), 1), repeats, cfg)
    res["numpy_reference"] = _py_time(np_step, [X[k] for k in range(K_np)], repeats, cfg)
    k_med = res["kernel"]["ns_per_call_median"]
    res["speedup_vs_numpy_x"] = res["numpy_reference"]["ns_per_call_median"] / k_med
    res["speedup_vs_dense_lu_x"] = res["dense_lu"]["ns_per_call_median"] / k_med
    res["speedup_vs_dense_lu_prefactored_x"] = res["dense_lu_prefactored"]["ns_per_call_median"] / k_med
    res["max_rel_diff"] = checks
    return res


def bench_plant(N, repeats, cfg, rng, log=_log_default, numpy_baseline=True):
    """Plant right-hand side of N elements: banded (O(N)) and dense (paper) paths, NumPy reference."""
    ffi, lib = _load(N, log)
    p = _params(SEED_SCENARIO["payload_kg"])
    arm_b = Arm(N, p, minv="banded")
    arm_d = Arm(N, p, minv="dense")
    K = cfg["states"]
    X = _random_states(rng, arm_b.n, K)
    tau = np.ascontiguousarray(rng.uniform(-1.0, 1.0, K))
    xd_b = arm_b.state_derivative(X, tau)
    xd_d = arm_d.state_derivative(X, tau)
    checks = dict(dense=_check_agree("dense (paper) plant RHS", N, xd_b, xd_d))
    res = dict(N=N, n=arm_b.n, nx=arm_b.nx, states=K,
               states_from="random: theta in [0, pi], |q| ~ 0.02, thetadot in [-2, 2], |qd| ~ 0.2; tau in [-1, 1]")
    if numpy_baseline:
        ref = _reference_arm(arm_b)
        K_np = min(K, 8 if N <= 12 else 3)
        xd_np = np.array([ref.state_derivative(X[k], tau[k]) for k in range(K_np)])
        checks["numpy_reference"] = _check_agree("NumPy reference plant RHS", N, xd_b[:K_np], xd_np)
    res["banded"] = _c_time(ffi, lib.flexarm_bench_state_derivative,
                            (arm_b._arm, K, _ptr(ffi, X), _ptr(ffi, tau)), repeats, cfg)
    res["dense"] = _c_time(ffi, lib.flexarm_bench_state_derivative,
                           (arm_d._arm, K, _ptr(ffi, X), _ptr(ffi, tau)), repeats, cfg)
    b_med = res["banded"]["ns_per_call_median"]
    res["banded_ns_per_call_per_N"] = b_med / N
    res["dense_ns_per_call_per_N"] = res["dense"]["ns_per_call_median"] / N
    res["speedup_banded_vs_dense_x"] = res["dense"]["ns_per_call_median"] / b_med
    if numpy_baseline:
        states = [(X[k], tau[k]) for k in range(K_np)]
        res["numpy_reference"] = _py_time(lambda xt: ref.state_derivative(xt[0], xt[1]), states, repeats, cfg)
        res["speedup_vs_numpy_x"] = res["numpy_reference"]["ns_per_call_median"] / b_med
    res["max_rel_diff"] = checks
    return res


def _make_sim(plant, ctrl, x0):
    """The seed's zero-order-hold loop as flexarm.sim.simulate builds it: (ClosedLoop, substeps)."""
    from .sim import ClosedLoop
    substeps = int(round(SEED_SCENARIO["control_period_s"] / SEED_SCENARIO["dt_s"]))
    return ClosedLoop(plant, ctrl, SEED_SCENARIO["dt_s"], substeps, x0=x0), substeps


def bench_closed_loop(repeats, cfg, log=_log_default):
    """One closed-loop sample and whole seed-scenario runs (C loop and flexarm.sim.simulate end to end)."""
    from .sim import simulate
    sc = SEED_SCENARIO
    _load(sc["plant_N"], log)
    _load(sc["ctrl_N"], log)
    p = _params(sc["payload_kg"])
    plant = Arm(sc["plant_N"], p)
    ctrl = NonlinearController(Arm(sc["ctrl_N"], p), theta_ref=sc["theta_ref_rad"])
    ffi, lib = plant._ffi, plant._lib
    x0 = np.zeros(plant.nx)
    loop, substeps = _make_sim(plant, ctrl, x0)
    sim = loop.sim
    K = cfg["states"]
    X = _trajectory_states(plant, ctrl, K, t_final=sc["t_final_s"])
    n_samples = int(round(sc["t_final_s"] / sc["control_period_s"]))
    runs = np.zeros(cfg["scenario_repeats"])
    try:
        sample = _c_time(ffi, lib.flexarm_bench_sim_sample, (sim, K, _ptr(ffi, X)), repeats, cfg)
        status = lib.flexarm_bench_sim_run(sim, _ptr(ffi, x0), n_samples, runs.size, _ptr(ffi, runs))
        if status != 0:
            raise BenchError(f"seed scenario run failed: {_compile.STATUS.get(status, 'status')} "
                             f"(status {status})")
        theta_end = float(sim.x[0])
    finally:
        loop._finalizer()
    wall = runs * 1e-9
    rt = sc["t_final_s"] / wall
    sim_walls = []
    for _ in range(cfg["simulate_repeats"]):
        t0 = time.perf_counter()
        r = simulate(plant, ctrl, sc["t_final_s"], control_period=sc["control_period_s"], dt=sc["dt_s"],
                     progress=False)
        sim_walls.append(time.perf_counter() - t0)
    sim_walls = np.array(sim_walls)
    period_ns = sc["control_period_s"] * 1e9
    return dict(
        sample=dict(plant_N=sc["plant_N"], ctrl_N=sc["ctrl_N"], substeps=substeps, dt_s=sc["dt_s"],
                    control_period_s=sc["control_period_s"], states=K,
                    states_from="the seed scenario's trajectory (each sample starts from one of its states)",
                    **sample,
                    realtime_x_median=period_ns / sample["ns_per_call_median"]),
        scenario=dict(**sc, n_samples=n_samples, repeats=int(runs.size),
                      wall_s_median=float(np.median(wall)), wall_s_min=float(wall.min()),
                      wall_s_max=float(wall.max()), realtime_x_median=float(np.median(rt)),
                      realtime_x_min=float(rt.min()), realtime_x_max=float(rt.max()),
                      theta_end_rad=theta_end,
                      simulate_wall_s_median=float(np.median(sim_walls)),
                      simulate_realtime_x_median=float(sc["t_final_s"] / np.median(sim_walls)),
                      simulate_rows=int(r.t.size)))


_DERIVE_SCRIPT = (
    "import json, sys, time\n"
    "t0 = time.perf_counter()\n"
    "from derive.emit import emit_model\n"
    "t1 = time.perf_counter()\n"
    "files, timings = emit_model(int(sys.argv[1]))\n"
    "t2 = time.perf_counter()\n"
    "print(json.dumps(dict(timings=timings, import_s=t1 - t0, emit_model_s=t2 - t1,\n"
    "                      c_bytes=sum(len(v) for v in files.values()))))\n")


def bench_derive(Ns, log=_log_default):
    """Derivation + emission time per N, each in a fresh interpreter (timings of emit_model and wall time)."""
    root = str(_compile.REPO)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    log = log or (lambda msg: None)
    out = []
    for N in Ns:
        log(f"derive: N={N} ...")
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _DERIVE_SCRIPT, str(N)], cwd=root, env=env,
                              capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise BenchError(f"derive N={N} failed:\n{proc.stderr.strip()[-2000:]}")
        d = json.loads(proc.stdout.strip().splitlines()[-1])
        stages = {f"{k}_s": float(v) for k, v in d["timings"].items()}
        out.append(dict(N=N, subprocess_wall_s=wall, import_s=d["import_s"], emit_model_s=d["emit_model_s"],
                        c_source_bytes=d["c_bytes"], stages=stages))
    return out


def machine_info():
    """Platform, CPU, compiler flags and library versions (no host names)."""
    import cffi
    info = dict(platform=platform.platform(), machine=platform.machine(), system=platform.system(),
                python=platform.python_version(), implementation=platform.python_implementation(),
                cpu_count=os.cpu_count(), numpy=np.__version__, cffi=cffi.__version__)
    try:
        info["load_average_1_5_15_min"] = [float(v) for v in os.getloadavg()]
    except (AttributeError, OSError):
        pass
    try:
        info["cpu_affinity_count"] = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        pass
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        build = _compile._load_build_module()
        info["compile_flags"] = list(build.compile_flags())
    except Exception:  # noqa: BLE001 - an installed copy without the source tree
        info["compile_flags"] = None
    import sysconfig
    info["cc"] = (sysconfig.get_config_var("CC") or "").split(" ")[0] or None
    try:
        import scipy
        info["scipy"] = scipy.__version__
    except ImportError:
        pass
    from . import __version__
    info["flexarm"] = __version__
    return info


def _growth(plant):
    """Least-squares fits of the banded RHS time against N: ns = a + b N and log ns = c + k log N."""
    if len(plant) < 2:
        return None
    N = np.array([r["N"] for r in plant], dtype=float)
    ns = np.array([r["banded"]["ns_per_call_median"] for r in plant])
    b, a = np.polyfit(N, ns, 1)
    k = np.polyfit(np.log(N), np.log(ns), 1)[0]
    big = N >= 6
    k_big = float(np.polyfit(np.log(N[big]), np.log(ns[big]), 1)[0]) if big.sum() >= 2 else None
    return dict(linear_fit_ns_intercept=float(a), linear_fit_ns_per_N=float(b), loglog_exponent=float(k),
                loglog_exponent_N_ge_6=k_big)


def _targets(result):
    out = []
    ctrl = {r["N"]: r for r in result["controller_step"]}
    plant = {r["N"]: r for r in result["plant_rhs"]}
    v = ctrl[2]["kernel"]["ns_per_call_median"] if 2 in ctrl else None
    out.append(dict(name="controller step N=2", target=f"< {TARGETS['ctrl_step_N2_ns']:g} ns", measured=v,
                    unit="ns", met=None if v is None else bool(v < TARGETS["ctrl_step_N2_ns"])))
    v = plant[6]["banded"]["ns_per_call_median"] if 6 in plant else None
    out.append(dict(name="plant RHS N=6 (banded)", target=f"< {TARGETS['plant_rhs_N6_ns']:g} ns", measured=v,
                    unit="ns", met=None if v is None else bool(v < TARGETS["plant_rhs_N6_ns"])))
    g = result.get("plant_rhs_growth")
    v = None if not g else (g["loglog_exponent_N_ge_6"] if g["loglog_exponent_N_ge_6"] is not None
                            else g["loglog_exponent"])
    out.append(dict(name="plant RHS growth in N (log-log exponent)",
                    target=f"linear: <= {TARGETS['plant_rhs_growth_exponent_max']:g}", measured=v, unit="",
                    met=None if v is None else bool(v <= TARGETS["plant_rhs_growth_exponent_max"])))
    sc = result.get("scenario")
    v = sc["realtime_x_median"] if sc else None
    out.append(dict(name="seed scenario (5 s, plant N=6, controller N=2)",
                    target=f">= {TARGETS['seed_realtime_x_min']:g}x real time", measured=v, unit="x real time",
                    met=None if v is None else bool(v >= TARGETS["seed_realtime_x_min"])))
    return out


# ---- entry points -----------------------------------------------------------------------------------------
def _check_ns(name, Ns):
    Ns = tuple(Ns)
    for N in Ns:
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
            raise ValueError(f"{name} must hold integers >= 1, got {N!r}")
    return tuple(dict.fromkeys(int(N) for N in Ns))


def run_bench(ctrl_Ns=DEFAULT_CTRL_NS, plant_Ns=DEFAULT_PLANT_NS, repeats=5, quick=False, derive=False,
              derive_Ns=DEFAULT_DERIVE_NS, closed_loop=True, numpy_plant=True, seed=0, log=_log_default):
    """Run the benchmarks; returns the JSON-ready dict of schema ``flexarm.bench/1``.

    Parameters
    ----------
    ctrl_Ns, plant_Ns : sequence of int
        Element counts of the controller step and of the plant right-hand side (any N >= 1; N not built in is
        derived and compiled on first use).
    repeats : int
        Repeats of every C timing (median and spread are over repeats).
    quick : bool
        Short budgets (a smoke run: figures are noisy).
    derive : bool
        Also time the SymPy derivation and C emission for ``derive_Ns`` (N=50 takes ~10 s).
    closed_loop : bool
        Time one closed-loop sample and the seed scenario.
    numpy_plant : bool
        Also time the NumPy reference plant right-hand side.
    seed : int
        Seed of the random states.
    log : callable or None
        Progress lines (default: print).

    Raises
    ------
    BenchError
        A baseline does not give the kernel's torque or xdot to rtol 1e-9, or a kernel failed.
    """
    if isinstance(repeats, bool) or not isinstance(repeats, (int, np.integer)) or repeats < 1:
        raise ValueError(f"repeats must be an integer >= 1, got {repeats!r}")
    ctrl_Ns = _check_ns("ctrl_Ns", ctrl_Ns)
    plant_Ns = _check_ns("plant_Ns", plant_Ns)
    derive_Ns = _check_ns("derive_Ns", derive_Ns)
    log = log or (lambda msg: None)
    cfg = _settings(quick, int(repeats))
    rng = np.random.default_rng(seed)
    t_start = time.perf_counter()
    result = dict(schema=SCHEMA, created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                  machine=machine_info(),
                  settings=dict(repeats=int(repeats), quick=bool(quick), seed=int(seed),
                                states_per_kernel=cfg["states"], c_budget_s_per_repeat=cfg["c_budget_s"],
                                numpy_budget_s_per_repeat=cfg["py_budget_s"], check_rtol=CHECK_RTOL,
                                min_batch_ns=2000.0, timer="CLOCK_MONOTONIC, batches of >= 2 us (C); "
                                "perf_counter_ns per call (NumPy)",
                                dense_lu="M(u) and M0 formed and LU-factored (partial pivoting) every call; "
                                         "'prefactored': M0's LU computed once"),
                  controller_step=[], plant_rhs=[])
    _compile._builtin()  # fail early with the install hint
    for N in ctrl_Ns:
        log(f"controller step N={N} ...")
        result["controller_step"].append(bench_controller(N, int(repeats), cfg, log))
    for N in plant_Ns:
        log(f"plant right-hand side N={N} ...")
        result["plant_rhs"].append(bench_plant(N, int(repeats), cfg, rng, log, numpy_baseline=numpy_plant))
    result["plant_rhs_growth"] = _growth(result["plant_rhs"])
    if closed_loop:
        log("closed loop: sample and seed scenario ...")
        result.update(bench_closed_loop(int(repeats), cfg, log))
    else:
        result["sample"] = result["scenario"] = None
    result["derive"] = bench_derive(derive_Ns, log) if derive else None
    result["machine"]["clock_resolution_ns"] = _Clock.resolution_ns
    result["machine"]["clock_overhead_ns"] = _Clock.overhead_ns
    result["targets"] = _targets(result)
    result["bench_wall_s"] = time.perf_counter() - t_start
    return result


def _ns(v):
    """A duration in ns as text with a fitting unit."""
    if v is None or not np.isfinite(v):
        return "-"
    if v < 1e3:
        return f"{v:.1f} ns"
    if v < 1e6:
        return f"{v / 1e3:.2f} µs"
    if v < 1e9:
        return f"{v / 1e6:.2f} ms"
    return f"{v / 1e9:.2f} s"


def _spread(st):
    return f"[{_ns(st['ns_per_call_min'])} - {_ns(st['ns_per_call_max'])}]"


def format_table(result):
    """The figures of ``result`` as a text table (medians, min-max over repeats, p99, speedups, targets)."""
    m = result["machine"]
    s = result["settings"]
    L = [f"flexarm bench ({result['schema']}): {s['repeats']} repeats{' (quick)' if s['quick'] else ''}; "
         f"median [min - max] over repeats, p99 per call (or per batch mean)",
         f"machine: {m.get('cpu_model', m['machine'])}, {m['cpu_count']} CPUs, "
         f"flags {' '.join(m['compile_flags'] or ['?'])}, numpy {m['numpy']}"]
    if result["controller_step"]:
        L.append("")
        L.append("Controller step (law (24)/(26)), per call")
        hdr = (f"  {'N':>3} {'kernel':>10} {'[min - max]':>23} {'p99':>10}   {'dense LU':>10} {'LU, M0 pre':>10}"
               f"   {'NumPy':>10}   {'vs LU':>7} {'vs LU pre':>9} {'vs NumPy':>9}")
        L.append(hdr)
        for r in result["controller_step"]:
            k = r["kernel"]
            L.append(f"  {r['N']:>3} {_ns(k['ns_per_call_median']):>10} {_spread(k):>23} "
                     f"{_ns(k['ns_per_call_p99']):>10}   {_ns(r['dense_lu']['ns_per_call_median']):>10} "
                     f"{_ns(r['dense_lu_prefactored']['ns_per_call_median']):>10}   "
                     f"{_ns(r['numpy_reference']['ns_per_call_median']):>10}   "
                     f"{r['speedup_vs_dense_lu_x']:>6.1f}x {r['speedup_vs_dense_lu_prefactored_x']:>8.1f}x "
                     f"{r['speedup_vs_numpy_x']:>8.0f}x")
    if result["plant_rhs"]:
        L.append("")
        L.append("Plant right-hand side state_derivative, per call")
        L.append(f"  {'N':>3} {'banded':>10} {'[min - max]':>23} {'p99':>10} {'per N':>9}   {'dense':>10} "
                 f"{'per N':>9} {'dense/banded':>12}   {'NumPy':>10} {'vs NumPy':>9}")
        for r in result["plant_rhs"]:
            b, d = r["banded"], r["dense"]
            npy = r.get("numpy_reference")
            L.append(f"  {r['N']:>3} {_ns(b['ns_per_call_median']):>10} {_spread(b):>23} "
                     f"{_ns(b['ns_per_call_p99']):>10} {_ns(r['banded_ns_per_call_per_N']):>9}   "
                     f"{_ns(d['ns_per_call_median']):>10} {_ns(r['dense_ns_per_call_per_N']):>9} "
                     f"{r['speedup_banded_vs_dense_x']:>11.2f}x   "
                     f"{_ns(npy['ns_per_call_median']) if npy else '-':>10} "
                     f"{(format(r['speedup_vs_numpy_x'], '.0f') + 'x') if npy else '-':>9}")
        g = result.get("plant_rhs_growth")
        if g:
            k6 = g["loglog_exponent_N_ge_6"]
            L.append(f"  fit: {g['linear_fit_ns_intercept']:.1f} ns + {g['linear_fit_ns_per_N']:.2f} ns x N; "
                     f"log-log exponent {g['loglog_exponent']:.2f}"
                     + (f" ({k6:.2f} for N >= 6)" if k6 is not None else ""))
    if result.get("sample"):
        sm, sc = result["sample"], result["scenario"]
        L.append("")
        L.append(f"Closed loop (plant N={sm['plant_N']}, controller N={sm['ctrl_N']}, {sm['substeps']} RK4 steps of "
                 f"{sm['dt_s']:g} s per {sm['control_period_s']:g} s sample)")
        L.append(f"  one sample: {_ns(sm['ns_per_call_median'])} {_spread(sm)}, p99 {_ns(sm['ns_per_call_p99'])}"
                 f" ({sm['p99_basis']}); {sm['realtime_x_median']:.0f}x real time")
        L.append(f"  seed scenario {sc['t_final_s']:g} s: C loop {sc['wall_s_median'] * 1e3:.2f} ms "
                 f"[{sc['wall_s_min'] * 1e3:.2f} - {sc['wall_s_max'] * 1e3:.2f}] = "
                 f"{sc['realtime_x_median']:.0f}x real time; flexarm.sim.simulate end to end "
                 f"{sc['simulate_wall_s_median'] * 1e3:.1f} ms = {sc['simulate_realtime_x_median']:.0f}x")
    if result.get("derive"):
        L.append("")
        L.append("Derivation + emission (fresh interpreter per N)")
        L.append(f"  {'N':>3} {'emit_model':>11} {'wall':>9} {'C source':>10}")
        for d in result["derive"]:
            L.append(f"  {d['N']:>3} {d['emit_model_s']:>10.2f}s {d['subprocess_wall_s']:>8.2f}s "
                     f"{d['c_source_bytes'] / 1024:>8.0f} KiB")
    L.append("")
    L.append("Targets (reported, not asserted)")
    for t in result.get("targets", []):
        v = t["measured"]
        if v is None:
            shown, verdict = "not measured", ""
        else:
            shown = _ns(v) if t["unit"] == "ns" else (f"{v:.0f}x" if t["unit"].startswith("x") else f"{v:.2f}")
            verdict = "met" if t["met"] else "NOT met"
        L.append(f"  {t['name']}: {shown} (target {t['target']}) {verdict}")
    return "\n".join(L)


def _us(v):
    return f"{v / 1e3:.3f} µs" if v < 1e4 else f"{v / 1e3:.1f} µs"


def _faster(x):
    return f"{x:.2f}x faster than" if x >= 1 else f"{1 / x:.2f}x slower than"


def verdict_lines(result):
    """One readable line per headline figure."""
    out = []
    for r in result["controller_step"]:
        out.append(f"controller step (N={r['N']}): {_us(r['kernel']['ns_per_call_median'])} median; "
                   f"{r['speedup_vs_numpy_x']:.0f}x faster than NumPy; "
                   f"{r['speedup_vs_dense_lu_x']:.1f}x faster than dense LU "
                   f"({r['speedup_vs_dense_lu_prefactored_x']:.1f}x with M0 prefactored)")
    for r in result["plant_rhs"]:
        line = (f"plant RHS (N={r['N']}): {_us(r['banded']['ns_per_call_median'])} median "
                f"({r['banded_ns_per_call_per_N']:.1f} ns per element); "
                f"{_faster(r['speedup_banded_vs_dense_x'])} the dense (paper) path")
        if "speedup_vs_numpy_x" in r:
            line += f"; {r['speedup_vs_numpy_x']:.0f}x faster than NumPy"
        out.append(line)
    if result.get("sample"):
        sm, sc = result["sample"], result["scenario"]
        out.append(f"closed-loop sample (plant N={sm['plant_N']}, controller N={sm['ctrl_N']}, "
                   f"{sm['substeps']} RK4 steps): {_us(sm['ns_per_call_median'])} median, "
                   f"p99 {_us(sm['ns_per_call_p99'])}")
        out.append(f"seed scenario ({sc['t_final_s']:g} s simulated): {sc['wall_s_median'] * 1e3:.1f} ms, "
                   f"{sc['realtime_x_median']:.0f}x real time "
                   f"(target >= {TARGETS['seed_realtime_x_min']:g}x); "
                   f"simulate() end to end {sc['simulate_realtime_x_median']:.0f}x")
    if result.get("derive"):
        out.append("derivation + emission: " + ", ".join(
            f"N={d['N']} {d['emit_model_s']:.2f} s" for d in result["derive"]))
    return out


def add_arguments(parser):
    """Options of ``flexarm bench``."""
    parser.add_argument("--ctrl-N", dest="ctrl_N", type=int, action="append", metavar="N",
                        help=f"controller elements (repeatable; default {' '.join(map(str, DEFAULT_CTRL_NS))})")
    parser.add_argument("--plant-N", dest="plant_N", type=int, action="append", metavar="N",
                        help=f"plant elements (repeatable; default {' '.join(map(str, DEFAULT_PLANT_NS))})")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per figure (default 5)")
    parser.add_argument("--quick", action="store_true", help="short time budgets (smoke run, noisy figures)")
    parser.add_argument("--json", metavar="FILE", default=None, help="write every figure as JSON to FILE")
    parser.add_argument("--derive", action="store_true",
                        help="also time the SymPy derivation + C emission per N (N=50 takes ~10 s)")
    parser.add_argument("--derive-N", dest="derive_N", type=int, action="append", metavar="N",
                        help=f"N for --derive (repeatable; default {' '.join(map(str, DEFAULT_DERIVE_NS))})")
    parser.add_argument("--no-closed-loop", dest="closed_loop", action="store_false",
                        help="skip the closed-loop sample and the seed scenario")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random states (default 0)")
    return parser


def main_from_args(args):
    """Run ``flexarm bench`` from parsed arguments; returns the exit status."""
    for name in ("ctrl_N", "plant_N", "derive_N"):
        for N in getattr(args, name, None) or ():
            if N < 1:
                print(f"flexarm bench: --{name.replace('_', '-')} must be >= 1, got {N}", file=sys.stderr)
                return 2
    if args.repeats < 1:
        print(f"flexarm bench: --repeats must be >= 1, got {args.repeats}", file=sys.stderr)
        return 2
    try:
        result = run_bench(ctrl_Ns=args.ctrl_N or DEFAULT_CTRL_NS, plant_Ns=args.plant_N or DEFAULT_PLANT_NS,
                           repeats=args.repeats, quick=args.quick, derive=args.derive,
                           derive_Ns=args.derive_N or DEFAULT_DERIVE_NS,
                           closed_loop=getattr(args, "closed_loop", True), seed=getattr(args, "seed", 0),
                           log=lambda msg: print(msg, file=sys.stderr, flush=True))
    except BenchError as exc:
        print(f"flexarm bench: {exc}", file=sys.stderr)
        return 1
    print(format_table(result))
    print()
    for line in verdict_lines(result):
        print(line)
    if args.json:
        tmp = args.json + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(result, fh, indent=2, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, args.json)
        print(f"\nwrote {args.json}")
    return 0


def main(argv=None):
    """``python -m flexarm.bench`` without the package CLI."""
    import argparse
    parser = add_arguments(argparse.ArgumentParser(prog="flexarm bench", description=__doc__.split("\n")[0]))
    return main_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
