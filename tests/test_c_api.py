"""The C API a real-time target links against: the generic entry points agree with the Python wrappers, and
the symbolic forcing of derive/ agrees with the hand-written O(N) per-step kernels."""

import numpy as np
import pytest

import flexarm
from flexarm.control import NonlinearController


def _ptr(arm, a):
    return arm._ffi.from_buffer("double[]", a)


@pytest.mark.parametrize("N", [1, 2, 6])
def test_generic_entry_points_match_api(N):
    rng = np.random.default_rng(N)
    arm = flexarm.Arm(N, flexarm.ArmParams.paper(m=0.3, damping=1e-3))
    x = rng.normal(size=arm.nx) * 0.05
    u, ud = x[: arm.n].copy(), x[arm.n:].copy()
    udd = np.empty(arm.n)
    assert arm._lib.flexarm_accel(arm._arm, _ptr(arm, u), _ptr(arm, ud), 0.7, _ptr(arm, udd)) == 0
    np.testing.assert_array_equal(udd, arm.accel(u, ud, 0.7))
    xd = np.empty(arm.nx)
    assert arm._lib.flexarm_state_derivative(arm._arm, _ptr(arm, x), 0.7, _ptr(arm, xd)) == 0
    np.testing.assert_array_equal(xd, arm.state_derivative(x, 0.7))


@pytest.mark.parametrize("N", [1, 2, 3, 6, 8])
def test_symbolic_forcing_equals_kernel_forces(N):
    """M(u) accel(u, ud, tau) = f(u, ud, tau): the CSE'd forcing (derive/) against the O(N) kernels (csrc/)."""
    rng = np.random.default_rng(10 + N)
    arm = flexarm.Arm(N, flexarm.ArmParams(L=0.8, EI=3.0, rho=0.2, Ih=0.02, m=0.4, damping=2e-3))
    for _ in range(3):
        u, ud = rng.normal(size=arm.n) * 0.05, rng.normal(size=arm.n)
        f = np.empty(arm.n)
        arm._model.forcing(arm._p, _ptr(arm, u), _ptr(arm, ud), 0.9, _ptr(arm, f))
        lhs = arm.mass_matrix(u) @ arm.accel(u, ud, 0.9)
        np.testing.assert_allclose(lhs, f, rtol=0, atol=1e-11 * np.abs(f).max())
        s = arm._model.rank_one_coeff(arm._p, _ptr(arm, u))
        M = arm.mass_matrix(u)
        assert M[0, 0] == pytest.approx(arm.mass_matrix(np.zeros(arm.n))[0, 0] + s, rel=1e-13)


def test_ctrl_step_entry_point():
    model = flexarm.Arm(2, flexarm.ArmParams.paper())
    ctrl = NonlinearController(model, theta_ref=1.0)
    x = np.linspace(-0.1, 0.1, model.nx)
    tau = model._ffi.new("double *")
    parts = np.empty(2)
    assert model._lib.flexarm_ctrl_step(ctrl._ctrl, _ptr(model, x), tau, _ptr(model, parts)) == 0
    assert tau[0] == ctrl.torque(x)
    assert tuple(parts) == ctrl.parts(x)


@pytest.mark.parametrize("N", [1, 3, 8])
def test_emitted_tip(N):
    arm = flexarm.Arm(N, flexarm.ArmParams(L=0.7))
    u = np.random.default_rng(N).normal(size=arm.n)
    out = np.empty(2)
    arm._model.tip(arm._p, _ptr(arm, u), _ptr(arm, out))
    assert out[0] == arm.tip_deflection(u) == u[2 * N - 1]
    assert out[1] == pytest.approx(arm.tip_position(u), rel=1e-15)


def test_status_names_cover_the_header():
    """flexarm._compile.STATUS names every status code of csrc/flexarm.h, with the same values as the cdef."""
    import re
    from pathlib import Path
    from flexarm._compile import STATUS
    root = Path(__file__).resolve().parent.parent
    enum = dict((name, int(v)) for name, v in re.findall(r"(FLEXARM_(?:OK|ERR_\w+)) = (-?\d+)",
                                                          (root / "csrc" / "flexarm.h").read_text()))
    cdef = dict((name, int(v)) for name, v in re.findall(r"#define (FLEXARM_(?:OK|ERR_\w+)) (-?\d+)",
                                                          (root / "csrc" / "flexarm_cdef.h").read_text()))
    assert enum and enum == cdef
    assert set(enum.values()) == set(STATUS)
    from flexarm.rt_report import STATUS_NAMES
    assert all(STATUS[k] == v for k, v in STATUS_NAMES.items())


@pytest.mark.parametrize("N", [1, 2, 6])
def test_specialized_and_general_forces_agree(N):
    """The undamped specialization (structural zeros dropped) and the general path give the same dynamics:
    a damping of 1e-300 s takes the general path and changes nothing measurable."""
    rng = np.random.default_rng(20 + N)
    fast = flexarm.Arm(N, flexarm.ArmParams.paper(m=0.2))
    general = flexarm.Arm(N, flexarm.ArmParams.paper(m=0.2, damping=1e-300))
    assert fast._arm.cache.sparse_diag == (1 if N > 1 else 0)   # N = 1: the only node is the tip
    X = rng.normal(size=(5, fast.nx)) * 0.05
    a, b = fast.state_derivative(X, 0.3), general.state_derivative(X, 0.3)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())
