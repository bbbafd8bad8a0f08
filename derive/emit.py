"""Emission of the per-N C kernels (header and source text) from a derived ArmModel."""

import hashlib
from pathlib import Path
import time

import sympy as sp

from . import GENERATOR_VERSION
from .model import PARAM_SYMBOLS, derive_model, tau

PARAM_FIELDS = {"L": "L", "EI": "EI", "rho": "rho", "Ih": "Ih", "m": "m", "beta": "damping"}
DERIVE_SOURCES = ("__init__.py", "shapes.py", "model.py", "printer.py", "emit.py", "write.py")


def input_hash(N):
    """sha256 over the derivation sources, N and the SymPy version: what determines the output bytes."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent
    for name in DERIVE_SOURCES:
        h.update(name.encode())
        h.update((here / name).read_bytes())
    h.update(f"N={N};sympy={sp.__version__}".encode())
    return h.hexdigest()


def _params_prelude(used):
    lines = [f"    const double {name} = p->{field};" for name, field in PARAM_FIELDS.items() if name in used]
    return "\n".join(lines) + ("\n" if lines else "")


class _Emitter:
    def __init__(self, model):
        self.model = model
        self.N = model.N
        self.n = model.n
        self.pre = f"flexarm_n{model.N}_"
        self.PRE = f"FLEXARM_N{model.N}_"

    # -- symbolic functions ---------------------------------------------------------------------------
    def _sym_function(self, signature, outputs, inputs, body_before="", body_after="", where=None):
        from .printer import cse_block
        where = where or signature.split("(")[0].split()[-1]
        block, used = cse_block(outputs, inputs, where)
        src = signature + "\n{\n" + _params_prelude(used) + body_before + block + "\n" + body_after + "}\n"
        return src

    def _zero(self, arr):
        return f"    for (int i = 0; i < {self.PRE}NQ * {self.PRE}NQ; ++i) {arr}[i] = 0.0;\n"

    def matrix_function(self, name, args, entries, inputs, arr):
        n = self.n
        outputs = [(f"{arr}[{i * n + j}]", e) for (i, j), e in sorted(entries.items()) if e != 0]
        sig = f"void {self.pre}{name}({args})"
        return self._sym_function(sig, outputs, inputs, body_before=self._zero(arr))

    def symbolic_functions(self):
        M = self.model
        n = self.n
        u, ud = list(M.u), list(M.ud)
        P = list(PARAM_SYMBOLS)
        cp = "const flexarm_params *p"
        out = []
        out.append(self.matrix_function("mass_matrix", f"{cp}, const double *u, double *M", M.mass, P + u, "M"))
        out.append(self.matrix_function("mass_matrix_bar0", f"{cp}, double *M", M.mass_bar0, P, "M"))
        out.append(self.matrix_function("stiffness_matrix", f"{cp}, double *K", M.stiffness, P, "K"))
        out.append(self.matrix_function("coriolis_matrix", f"{cp}, const double *u, const double *ud, double *C",
                                        M.coriolis, P + u + ud, "C"))
        cud = [0] * n
        for (k, j), e in M.coriolis.items():
            cud[k] += e * ud[j]
        ku = [0] * n
        for (k, j), e in M.stiffness.items():
            ku[k] += e * (u[j] + P[5] * ud[j])
        out.append(self._sym_function(
            f"void {self.pre}coriolis_vector({cp}, const double *u, const double *ud, double *Cud)",
            [(f"Cud[{k}]", cud[k]) for k in range(n)], P + u + ud))
        out.append(self._sym_function(
            f"void {self.pre}energy({cp}, const double *u, const double *ud, double *TV)",
            [("TV[0]", M.kinetic), ("TV[1]", M.strain)], P + u + ud))
        b = [tau] + [0] * (n - 1)
        out.append(self._sym_function(
            f"void {self.pre}forcing({cp}, const double *u, const double *ud, double tau, double *f)",
            [(f"f[{k}]", b[k] - cud[k] - ku[k]) for k in range(n)], P + u + ud + [tau]))
        out.append(self._sym_function(
            f"void {self.pre}forcing_linear({cp}, const double *u, const double *ud, double tau, double *f)",
            [(f"f[{k}]", b[k] - ku[k]) for k in range(n)], P + u + ud + [tau]))
        out.append(self._sym_function(
            f"double {self.pre}rank_one_coeff({cp}, const double *u)",
            [("const double s", M.rank_one_coeff)], P + u, body_after="    return s;\n"))
        return out

    # -- rank-two inverse update (Appendix A) -------------------------------------------------------------
    def minv_functions(self):
        n, pre, PRE = self.n, self.pre, self.PRE
        nq = n - 1
        bw = 3
        w = bw + 1
        tip = self.model.tip_index
        upd = f"""/* Coefficients of M^-1 v = x - alpha w1 - beta w2, where x = M_bar_0^-1 v and
 * M = M_bar_0 + s e1 e1^T + m d2 d2^T (Appendix A, signed rank-one form of its first update). */
static int {pre}update(const flexarm_arm *arm, double s, double m, double x0, double xtip,
                       double *alpha, double *beta)
{{
    const flexarm_cache *c = &arm->cache;
    const double den1 = 1.0 + s * c->g11;
    if (!(den1 > 0.0)) return isfinite(s) ? FLEXARM_ERR_NOT_PD : FLEXARM_ERR_NONFINITE;
    const double a = s * x0 / den1;
    const double c1 = s * c->g12 / den1;
    const double den2 = 1.0 + m * (c->g22 - c1 * c->g12);
    if (!(den2 > 0.0)) return isfinite(m) ? FLEXARM_ERR_NOT_PD : FLEXARM_ERR_NONFINITE;
    const double r = arm->params.L * (x0 - a * c->w1[0]) + (xtip - a * c->w1[{tip}]);
    const double b = m * r / den2;
    *alpha = a - b * c1;
    *beta = b;
    return FLEXARM_OK;
}}
"""
        lines = [f"""/* M(s, m)^-1 v in O(N): banded Cholesky of M_qq, Schur complement for theta, rank-two update. */
int {pre}minv_apply(const flexarm_arm *arm, double s, double m, const double *v, double *out)
{{
    const flexarm_cache *c = &arm->cache;
    const double *B = c->band;
    double z[{nq}];
    /* forward substitution: Lchol y = v[1:] (diagonal slots hold 1/Lchol_ii) */"""]
        for i in range(nq):
            terms = "".join(f" - B[{i * w + k}] * z[{i - k}]" for k in range(1, bw + 1) if i - k >= 0)
            lines.append(f"    z[{i}] = (v[{i + 1}]{terms}) * B[{i * w}];")
        lines.append("    /* back substitution: Lchol^T z = y */")
        for i in reversed(range(nq)):
            terms = "".join(f" - B[{(i + k) * w + k}] * z[{i + k}]" for k in range(1, bw + 1) if i + k < nq)
            lines.append(f"    z[{i}] = (z[{i}]{terms}) * B[{i * w}];")
        gz = " + ".join(f"c->g[{i}] * z[{i}]" for i in range(nq))
        lines.append(f"    const double x0 = c->schur_inv * (v[0] - ({gz}));")
        lines.append(f"    const double xtip = z[{tip - 1}] - c->gw[{tip - 1}] * x0;")
        lines.append("    double alpha, beta;")
        lines.append(f"    const int status = {pre}update(arm, s, m, x0, xtip, &alpha, &beta);")
        lines.append("    if (status != FLEXARM_OK) return status;")
        lines.append("    out[0] = x0 - alpha * c->w1[0] - beta * c->w2[0];")
        lines.append(f"    for (int i = 0; i < {nq}; ++i)")
        lines.append("        out[i + 1] = z[i] - c->gw[i] * x0 - alpha * c->w1[i + 1] - beta * c->w2[i + 1];")
        lines.append("    return FLEXARM_OK;\n}\n")
        dense = f"""/* M(s, m)^-1 v by the paper's path: precomputed dense M_bar_0^-1, O(N^2), then the same update. */
int {pre}minv_apply_dense(const flexarm_arm *arm, double s, double m, const double *v, double *out)
{{
    const flexarm_cache *c = &arm->cache;
    double x[{PRE}NQ];
    for (int i = 0; i < {PRE}NQ; ++i) {{
        double acc = 0.0;
        for (int j = 0; j < {PRE}NQ; ++j) acc += c->ainv[i * {PRE}NQ + j] * v[j];
        x[i] = acc;
    }}
    double alpha, beta;
    const int status = {pre}update(arm, s, m, x[0], x[{tip}], &alpha, &beta);
    if (status != FLEXARM_OK) return status;
    for (int i = 0; i < {PRE}NQ; ++i) out[i] = x[i] - alpha * c->w1[i] - beta * c->w2[i];
    return FLEXARM_OK;
}}
"""
        return [upd, "\n".join(lines), dense]

    def dynamics_functions(self):
        pre, PRE = self.pre, self.PRE
        return [f"""/* udd = M(u)^-1 (b tau - C(u, ud) ud - K u - beta K ud). */
int {pre}accel(const flexarm_arm *arm, const double *u, const double *ud, double tau, double *udd)
{{
    double f[{PRE}NQ];
    {pre}forcing(&arm->params, u, ud, tau, f);
    const double s = {pre}rank_one_coeff(&arm->params, u);
    if (arm->minv_method == FLEXARM_MINV_DENSE) return {pre}minv_apply_dense(arm, s, arm->params.m, f, udd);
    return {pre}minv_apply(arm, s, arm->params.m, f, udd);
}}

/* xdot = [ud, udd] for x = [u, ud]. */
int {pre}state_derivative(const flexarm_arm *arm, const double *x, double tau, double *xdot)
{{
    for (int i = 0; i < {PRE}NQ; ++i) xdot[i] = x[{PRE}NQ + i];
    return {pre}accel(arm, x, x + {PRE}NQ, tau, xdot + {PRE}NQ);
}}
"""]

    def controller_function(self):
        pre, PRE, n = self.pre, self.PRE, self.n
        nx = 2 * n
        return f"""/* The nonlinear feedback law (24)/(26), matrix-free:
 *   e = x - X_ref, tau = F e + p_eps(e),
 *   (Delta A + Delta B F) e = [0; h], h = M^-1 (b F e - C qd - K q - beta K qd) - M0^-1 (b F e - K q - beta K qd),
 *   B^T P e = (M^-1 e1) . (P e)_lower, e^T P (Delta A + Delta B F) e = (P e)_lower . h.
 * M is the controller's model with the payload it believes (arm->params.m); M0 that model at rest under
 * c->m_nominal. Only the lower half of P e is needed: n x nx multiplications dominate the cost. */
int {pre}ctrl_step(const flexarm_ctrl *c, const double *x, double *tau, double *parts)
{{
    const flexarm_arm *arm = c->arm;
    const flexarm_params *p = &arm->params;
    const double *P = c->P;
    const double *F = c->F;
    double e[{PRE}NX];
    for (int i = 0; i < {PRE}NX; ++i) e[i] = x[i];
    e[0] -= c->theta_ref;
    double fe = 0.0;
    for (int i = 0; i < {PRE}NX; ++i) fe += F[i] * e[i];
    double pe[{PRE}NQ];
    for (int i = 0; i < {PRE}NQ; ++i) {{
        const double *row = P + ({PRE}NQ + i) * {PRE}NX;
        double acc = 0.0;
        for (int j = 0; j < {PRE}NX; ++j) acc += row[j] * e[j];
        pe[i] = acc;
    }}
    double f0[{PRE}NQ], f1[{PRE}NQ], cud[{PRE}NQ], h0[{PRE}NQ], h1[{PRE}NQ], mb[{PRE}NQ];
    {pre}forcing_linear(p, x, x + {PRE}NQ, fe, f0);
    {pre}coriolis_vector(p, x, x + {PRE}NQ, cud);
    for (int i = 0; i < {PRE}NQ; ++i) f1[i] = f0[i] - cud[i];
    const double s = {pre}rank_one_coeff(p, x);
    int status = {pre}minv_apply(arm, s, p->m, f1, h1);
    if (status != FLEXARM_OK) return status;
    status = {pre}minv_apply(arm, 0.0, c->m_nominal, f0, h0);
    if (status != FLEXARM_OK) return status;
    /* M^-1 e1 = w1 - alpha w1 - beta w2, with M_bar_0^-1 e1 = w1 from the cache */
    {{
        const flexarm_cache *k = &arm->cache;
        double alpha, beta;
        status = {pre}update(arm, s, p->m, k->w1[0], k->w1[{n - 2}], &alpha, &beta);
        if (status != FLEXARM_OK) return status;
        for (int i = 0; i < {PRE}NQ; ++i) mb[i] = (1.0 - alpha) * k->w1[i] - beta * k->w2[i];
    }}
    double w = 0.0, num = 0.0;
    for (int i = 0; i < {PRE}NQ; ++i) {{
        w += mb[i] * pe[i];
        num += pe[i] * (h1[i] - h0[i]);
    }}
    const double nb = w * w;
    const double pe_eps = -w * num / (nb >= c->eps ? nb : c->eps);
    *tau = fe + pe_eps;
    if (parts) {{
        parts[0] = fe;
        parts[1] = pe_eps;
    }}
    return isfinite(*tau) ? FLEXARM_OK : FLEXARM_ERR_NONFINITE;
}}
"""

    # -- files --------------------------------------------------------------------------------------------
    def stamp(self):
        return (f"/* Generated by flexarm derive {GENERATOR_VERSION} with SymPy {sp.__version__}; "
                f"N = {self.N}.\n * Inputs sha256: {input_hash(self.N)}\n * Do not edit: "
                f"regenerate with `make generate N={self.N}`. */\n")

    def header(self):
        N, n, pre, PRE = self.N, self.n, self.pre, self.PRE
        slots = [f"    {PRE}U_THETA = 0,         /* hub angle, rad */"]
        for j in range(1, N + 1):
            slots.append(f"    {PRE}U_W{j} = {2 * j - 1},  /* displacement of node {j} at X = {j}L/{N}, m */")
            slots.append(f"    {PRE}U_SLOPE{j} = {2 * j},  /* rotation of node {j}, rad */")
        slots.append(f"    {PRE}U_TIP = {n - 2}  /* tip deflection y_tip = q_{2 * N + 1}, m */")
        cp = "const flexarm_params *p"
        protos = f"""void {pre}mass_matrix({cp}, const double *u, double *M);
void {pre}mass_matrix_bar0({cp}, double *M);
void {pre}stiffness_matrix({cp}, double *K);
void {pre}coriolis_matrix({cp}, const double *u, const double *ud, double *C);
void {pre}coriolis_vector({cp}, const double *u, const double *ud, double *Cud);
void {pre}energy({cp}, const double *u, const double *ud, double *TV);
void {pre}forcing({cp}, const double *u, const double *ud, double tau, double *f);
void {pre}forcing_linear({cp}, const double *u, const double *ud, double tau, double *f);
double {pre}rank_one_coeff({cp}, const double *u);
int {pre}minv_apply(const flexarm_arm *arm, double s, double m, const double *v, double *out);
int {pre}minv_apply_dense(const flexarm_arm *arm, double s, double m, const double *v, double *out);
int {pre}accel(const flexarm_arm *arm, const double *u, const double *ud, double tau, double *udd);
int {pre}state_derivative(const flexarm_arm *arm, const double *x, double tau, double *xdot);
int {pre}ctrl_step(const flexarm_ctrl *c, const double *x, double *tau, double *parts);
extern const flexarm_model {pre}model;
"""
        guard = f"FLEXARM_N{N}_H"
        return (self.stamp() + f"""#ifndef {guard}
#define {guard}

#include "flexarm.h"

#ifdef __cplusplus
extern "C" {{
#endif

#define {PRE}N {N}    /* number of elements */
#define {PRE}NQ {n}   /* generalized coordinates u = [theta, q3, ..., q_{2 * N + 2}] */
#define {PRE}NX {2 * n}   /* state x = [u, ud] */

/* Slots of u (and, offset by {PRE}NQ, of ud in x). Matrices are row-major {PRE}NQ x {PRE}NQ. */
enum {{
""" + "\n".join(slots) + f"""
}};

/* Symbolic kernels (CSE'd): M(u), M_bar_0, K, C(u, ud) (Christoffel, row k column j), C ud, [T, V] in J,
 * f = b tau - C ud - K u - beta K ud, f_lin = b tau - K u - beta K ud, s = q^T D q (m11 = m11_0 + m L^2 + s).
 * Rank-two inverse: M^-1 v for M = M_bar_0 + s e1 e1^T + m d2 d2^T, O(N) banded or the paper's dense path. */
""" + protos + f"""
#ifdef __cplusplus
}}
#endif
#endif /* {guard} */
""")

    def source(self):
        pre = self.pre
        parts = [self.stamp(), f'#include "flexarm_n{self.N}.h"\n#include <math.h>\n']
        parts += self.symbolic_functions()
        parts += self.minv_functions()
        parts += self.dynamics_functions()
        parts.append(self.controller_function())
        parts.append(f"""const flexarm_model {pre}model = {{
    {self.N}, {self.n}, {2 * self.n}, "{input_hash(self.N)[:16]}",
    {pre}mass_matrix, {pre}mass_matrix_bar0, {pre}stiffness_matrix, {pre}coriolis_matrix,
    {pre}coriolis_vector, {pre}energy, {pre}forcing, {pre}rank_one_coeff,
    {pre}minv_apply, {pre}minv_apply_dense, {pre}accel, {pre}state_derivative, {pre}ctrl_step
}};
""")
        return "\n".join(parts)


def emit_model(N, log=None):
    """Derive and emit the C kernels for N elements.

    Returns
    -------
    dict
        ``{"flexarm_nN.h": text, "flexarm_nN.c": text}`` and, under ``"timings"``, seconds per stage.
    """
    t0 = time.perf_counter()
    model = derive_model(N, log=log)
    t1 = time.perf_counter()
    em = _Emitter(model)
    files = {f"flexarm_n{N}.h": em.header(), f"flexarm_n{N}.c": em.source()}
    t2 = time.perf_counter()
    if log:
        log(f"N={N}: emitted C ({sum(len(v) for v in files.values()) // 1024} KiB, {t2 - t1:.2f} s)")
    timings = dict(model.timings, derive=t1 - t0, emit=t2 - t1, total=t2 - t0)
    return files, timings
