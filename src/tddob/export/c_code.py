"""The law as dependency-free C99: ``NAME.h``, ``NAME.c`` and the golden-vector check.

One sampling instant of the exported law is what the Python controller's ``step`` and
``commit`` do (:class:`~tddob.controllers.linear.LinearController`), on one vector

    z = [x (NX) | u = q_d, v_d, a_d, q, v, a (6 NV) | tau_applied (NV)]

``NAME_command``: y = [C D] [x; u], tau = clip(y[:NV], -L, L) (the saturation);
``NAME_commit(tau_applied)``: d_hat += F tau_applied, x+ = [A B E] z;
``NAME_step`` = command, then commit of its own tau (what a drive that applies the command
does). The matrices are printed with ``%.17g`` (every double round-trips), the sums run
in column order, no fused multiply-add is asked for; only ``<math.h>`` (HUGE_VAL) is
included; nothing is allocated and nothing global holds state.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tddob.export.law import ExportedLaw

__all__ = ["render_header", "render_source", "render_golden_test", "c_number", "STRICT_FLAGS"]

#: the flags the export is checked with (the issue's): warnings are errors
STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")


def c_number(x: float) -> str:
    """A double as a C literal that reads back to the same double (``%.17g``; HUGE_VAL)."""
    x = float(x)
    if math.isnan(x):
        raise ValueError("NaN has no C literal here")  # a law never holds NaN (validated)
    if math.isinf(x):
        return "HUGE_VAL" if x > 0 else "-HUGE_VAL"
    text = f"{x:.17g}"
    return text if any(c in text for c in ".en") else text + ".0"


def c_string(s: str) -> str:
    """A C string literal; every byte outside printable ASCII as a three-digit octal escape."""
    out = []
    for b in s.encode("utf-8"):
        ch = chr(b)
        if ch in '"\\':
            out.append("\\" + ch)
        elif 32 <= b < 127:
            out.append(ch)
        else:
            out.append(f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def _ascii(s: str) -> str:
    """Comment text in ASCII (M̂ -> M^, q̈ -> q'', ...)."""
    s = s.replace("\u0302", "^").replace("\u0308", "''").replace("\u0307", "'")
    return s.encode("ascii", "replace").decode("ascii").replace("*/", "* /")


def _matrix(name: str, M: np.ndarray, comment: str) -> list[str]:
    rows, cols = M.shape
    lines = [f"/* {comment} */", f"static const double {name}[{rows}][{cols}] = {{"]
    for i in range(rows):
        lines.append("    {" + ", ".join(c_number(v) for v in M[i]) + "},")
    lines.append("};")
    return lines


def _field(key: str, value: Any, nv: int) -> tuple[str, str] | None:
    """(declaration, initializer) of one parameter in NAME_params, or None to leave it out."""
    ident = "sampling_time" if key == "T" else "".join(
        c if c.isalnum() else "_" for c in key.lower())
    if value is None:
        return None
    if isinstance(value, bool):
        return f"int {ident};", "1" if value else "0"
    if isinstance(value, int):
        return f"int {ident};", str(value)
    if isinstance(value, float):
        return f"double {ident};", c_number(value)
    if isinstance(value, str):
        return f"const char *{ident};", c_string(value)
    if isinstance(value, (list, tuple)):
        arr = np.asarray([[_num(v) for v in row] for row in value] if value and
                         isinstance(value[0], (list, tuple)) else [_num(v) for v in value])
        if arr.shape == (nv,):
            return f"double {ident}[{nv}];", "{" + ", ".join(c_number(v) for v in arr) + "}"
        if arr.shape == (nv, nv):
            rows = ", ".join("{" + ", ".join(c_number(v) for v in r) + "}" for r in arr)
            return f"double {ident}[{nv}][{nv}];", "{" + rows + "}"
    return None  # anything else is recorded in the YAML and the JSON, not here


def _num(v: Any) -> float:
    if isinstance(v, str):
        return {"inf": math.inf, "-inf": -math.inf}[v]
    return float(v)


def param_fields(ex: ExportedLaw) -> list[tuple[str, str]]:
    fields = [(f"const char *joint_names[{ex.nv}];",
               "{" + ", ".join(c_string(j) for j in ex.joint_names) + "}"),
              ("const char *robot;", c_string(ex.robot)),
              ("const char *label;", c_string(ex.label))]
    seen = {"joint_names", "robot", "label"}
    for key, value in ex.params.items():
        f = _field(key, value, ex.nv)
        if f is not None:
            ident = f[0].rstrip(";").split()[-1].split("[")[0].lstrip("*")
            if ident not in seen:
                seen.add(ident)
                fields.append(f)
    return fields


def render_header(ex: ExportedLaw, name: str, *, generator: str) -> str:
    law = ex.law
    nv, nx = law.nv, law.nx
    ny = len(law.outputs) * nv
    N = name.upper()
    guard = f"{N}_H"
    states = ", ".join(law.states) or "none"
    fields = "\n".join(f"    {decl}" for decl, _ in param_fields(ex))
    uses_a = int(ex.uses_acceleration)
    return f"""/* {name}.h: the control law {_ascii(ex.label)} for {_ascii(ex.robot)},
 * exported by {generator}.
 *
 * One discrete-time linear law at the sampling time {name.upper()}_T [s], with its own
 * saturation and the bookkeeping of the applied torque (tau(t - T) of the DOBs):
 *
 *   y   = [C D] [x; u]           tau = clip(y[0..NV), -tau_limit, tau_limit)
 *                                (then, with {N}_HAS_RATE_LIMIT, into tau(t - T) +- rate T)
 *   x+  = [A B E] [x; u; tau]    (tau: the torque applied over the coming period)
 *
 * u = [q_d, v_d, a_d, q, v, a]: reference position [rad], velocity [rad/s],
 * acceleration [rad/s^2], and the measured ones, each NV values in joint order
 * ({", ".join(ex.joint_names)}); continuous joints as unwrapped angles. The state x
 * holds: {states} (NV values each).
 *
 * Use: {name}_init once with the measured q0, v0 (the law takes the arm as moving at
 * v0 before t = 0 and tau(-T) = 0); then at every sampling instant either
 * {name}_step (the drive applies the command) or {name}_command, then
 * {name}_commit with the torque the drive really applied.
 * a[] is read only when {N}_USES_ACCELERATION is 1 (else it may be NULL).
 * Dependency-free C99: no allocation, no global state; one NAME_state per arm.
 */
#ifndef {guard}
#define {guard}

#ifdef __cplusplus
extern "C" {{
#endif

#define {N}_NV {nv}            /* joints */
#define {N}_NX {nx}            /* the law's state (the entries of x) */
#define {N}_NY {ny}            /* outputs: tau, then d_hat when {N}_HAS_ESTIMATE */
#define {N}_NZ {nx + 7 * nv}   /* [x | u | tau_applied] */
#define {N}_T {c_number(law.T)}  /* sampling time [s] */
#define {N}_USES_ACCELERATION {uses_a}
#define {N}_HAS_ESTIMATE {int(law.has_estimate)}
#define {N}_HAS_SATURATION {int(law.tau_limit is not None)}
#define {N}_HAS_RATE_LIMIT {int(ex.rate_step is not None)}

typedef struct {{
    double z[{N}_NZ];  /* [x | u | tau_applied] of the current instant */
    double y[{N}_NY];  /* the last command's outputs: tau (saturated), then d_hat [N m] */
}} {name}_state;

/* The law's parameters as exported (constants; see {name}.yaml for their meaning). */
typedef struct {{
{fields}
}} {name}_params;

void {name}_init({name}_state *s, const double q0[], const double v0[]);
void {name}_step({name}_state *s, const double q_d[], const double v_d[], const double a_d[],
{" " * (len(name) + 11)}const double q[], const double v[], const double a[], double tau[]);
void {name}_command({name}_state *s, const double q_d[], const double v_d[],
{" " * (len(name) + 14)}const double a_d[], const double q[], const double v[],
{" " * (len(name) + 14)}const double a[], double tau[]);
void {name}_commit({name}_state *s, const double tau_applied[]);
/* the disturbance estimate of the last command [N m] (zeros when {N}_HAS_ESTIMATE is 0) */
void {name}_estimate(const {name}_state *s, double d_hat[]);
const {name}_params *{name}_parameters(void);
unsigned long {name}_state_size(void);  /* sizeof({name}_state), for foreign callers */

#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""


def render_source(ex: ExportedLaw, name: str, *, generator: str) -> str:
    law = ex.law
    nv, nx = law.nv, law.nx
    N = name.upper()
    GY = np.concatenate((law.C, law.D), axis=1)  # (ny, nx + nu)
    has_F = law.post_output
    lines: list[str] = [
        f"/* {name}.c: generated by {generator}; do not edit (re-export instead). */",
        f'#include "{name}.h"', "", "#include <math.h>", "",
        f"/* the signals u = [q_d, v_d, a_d, q, v, a] sit at z[{N}_NX + k {N}_NV + j] */",
        f"#define {N}_U0 {N}_NX", f"#define {N}_TAU0 ({N}_NX + 6 * {N}_NV)", ""]
    lines += _matrix(f"{N}_GY", GY, "[C D]: the outputs from [x; u]")
    if has_F:
        lines += _matrix(f"{N}_F", law.F, "F: the outputs after tau_cmd from tau_applied")
    if nx:
        lines += _matrix(f"{N}_GX", law.state_gain(), "[A B E]: the next state from z")
        lines += _matrix(f"{N}_X0", law.X0, "X0: x_0 from [q0; v0]")
    if ex.rate_step is not None:
        lines += ["/* the rate limit |tau_j - tau_applied_j(t - T)| <= R_j = rate_j T [N m] */",
                  f"static const double {N}_RATE_STEP[{nv}] = {{"
                  + ", ".join(c_number(v) for v in ex.rate_step) + "};"]
    if law.tau_limit is not None:
        lines += ["/* the saturation |tau_j| <= L_j [N m] (HUGE_VAL: none) */",
                  f"static const double {N}_TAU_LIMIT[{nv}] = {{"
                  + ", ".join(c_number(v) for v in law.tau_limit) + "};"]
    fields = param_fields(ex)
    lines += ["", f"static const {name}_params {N}_PARAMS = {{"]
    lines += [f"    {init}," for _, init in fields]
    lines += ["};", ""]
    # init
    lines += [f"void {name}_init({name}_state *s, const double q0[], const double v0[])", "{",
              "    int i;"]
    if nx:
        lines += ["    int k;"]
    lines += [f"    for (i = 0; i < {N}_NZ; ++i) s->z[i] = 0.0;",
              f"    for (i = 0; i < {N}_NY; ++i) s->y[i] = 0.0;"]
    if nx:
        lines += [f"    for (i = 0; i < {N}_NX; ++i) {{", "        double acc = 0.0;",
                  f"        for (k = 0; k < {N}_NV; ++k) acc += q0[k] * {N}_X0[i][k];",
                  f"        for (k = 0; k < {N}_NV; ++k) acc += v0[k] * {N}_X0[i][{N}_NV + k];",
                  "        s->z[i] = acc;", "    }"]
    else:
        lines += ["    (void)q0;", "    (void)v0;"]
    lines += ["}", ""]
    # command
    uses_a = ex.uses_acceleration
    lines += [f"void {name}_command({name}_state *s, const double q_d[], const double v_d[],",
              "    const double a_d[], const double q[], const double v[], const double a[],",
              "    double tau[])", "{", "    int i, k;",
              f"    double *u = s->z + {N}_U0;",
              f"    for (i = 0; i < {N}_NV; ++i) {{",
              "        u[i] = q_d[i];", f"        u[{N}_NV + i] = v_d[i];",
              f"        u[2 * {N}_NV + i] = a_d[i];", f"        u[3 * {N}_NV + i] = q[i];",
              f"        u[4 * {N}_NV + i] = v[i];"]
    lines += [f"        u[5 * {N}_NV + i] = a[i];"] if uses_a else []
    lines += ["    }"]
    lines += [] if uses_a else ["    (void)a;"]
    lines += [f"    for (i = 0; i < {N}_NY; ++i) {{", "        double acc = 0.0;",
              f"        for (k = 0; k < {N}_NX + 6 * {N}_NV; ++k) acc += {N}_GY[i][k] * s->z[k];",
              "        s->y[i] = acc;", "    }"]
    if law.tau_limit is not None:
        lines += [f"    for (i = 0; i < {N}_NV; ++i) {{",
                  f"        if (s->y[i] > {N}_TAU_LIMIT[i]) s->y[i] = {N}_TAU_LIMIT[i];",
                  f"        if (s->y[i] < -{N}_TAU_LIMIT[i]) s->y[i] = -{N}_TAU_LIMIT[i];",
                  "    }"]
    if ex.rate_step is not None:
        lines += [f"    for (i = 0; i < {N}_NV; ++i) {{  /* against the torque applied last */",
                  f"        const double hi = s->z[{N}_TAU0 + i] + {N}_RATE_STEP[i];",
                  f"        const double lo = s->z[{N}_TAU0 + i] - {N}_RATE_STEP[i];",
                  "        if (s->y[i] > hi) s->y[i] = hi;",
                  "        if (s->y[i] < lo) s->y[i] = lo;", "    }"]
    lines += [f"    for (i = 0; i < {N}_NV; ++i) tau[i] = s->y[i];", "}", ""]
    # commit
    lines += [f"void {name}_commit({name}_state *s, const double tau_applied[])", "{",
              "    int i;"]
    if nx or has_F:
        lines += ["    int k;"]
    if nx:
        lines += [f"    double next[{N}_NX];"]
    lines += [f"    for (i = 0; i < {N}_NV; ++i) s->z[{N}_TAU0 + i] = tau_applied[i];"]
    if has_F:
        lines += [f"    for (i = {N}_NV; i < {N}_NY; ++i) {{", "        double acc = 0.0;",
                  f"        for (k = 0; k < {N}_NV; ++k) acc += {N}_F[i][k] * tau_applied[k];",
                  "        s->y[i] += acc;", "    }"]
    if nx:
        lines += [f"    for (i = 0; i < {N}_NX; ++i) {{", "        double acc = 0.0;",
                  f"        for (k = 0; k < {N}_NZ; ++k) acc += {N}_GX[i][k] * s->z[k];",
                  "        next[i] = acc;", "    }",
                  f"    for (i = 0; i < {N}_NX; ++i) s->z[i] = next[i];"]
    lines += ["}", ""]
    # step, estimate, parameters, size
    lines += [f"void {name}_step({name}_state *s, const double q_d[], const double v_d[],",
              "    const double a_d[], const double q[], const double v[], const double a[],",
              "    double tau[])", "{",
              f"    {name}_command(s, q_d, v_d, a_d, q, v, a, tau);",
              f"    {name}_commit(s, tau);", "}", "",
              f"void {name}_estimate(const {name}_state *s, double d_hat[])", "{", "    int i;",
              f"    for (i = 0; i < {N}_NV; ++i)",
              f"        d_hat[i] = {N}_HAS_ESTIMATE ? s->y[{N}_NV + i] : 0.0;"
              if law.has_estimate else "        d_hat[i] = 0.0;",
              "}" if law.has_estimate else "    (void)s;\n}", "",
              f"const {name}_params *{name}_parameters(void)", "{",
              f"    return &{N}_PARAMS;", "}", "",
              f"unsigned long {name}_state_size(void)", "{",
              f"    return (unsigned long)sizeof({name}_state);", "}", ""]
    return "\n".join(lines)


def render_golden_test(name: str, *, generator: str) -> str:
    """A C99 program: ``NAME_golden_test FILE.csv [TOL]`` replays the golden run (per row:
    command on the row's inputs, then commit of the row's applied tau) and prints the largest
    |tau - tau_golden| / max(1, |tau_golden|) (and of d_hat); exit 0 when both are within
    TOL (default 1e-9), 1 otherwise, 2 on a bad file."""
    N = name.upper()
    return f"""/* {name}_golden_test.c: the golden vectors of {name} against its C step
 * (generated by {generator}).
 * Build: cc -std=c99 -O2 {name}_golden_test.c {name}.c -o {name}_golden_test
 * Run:   ./{name}_golden_test {name}_golden.csv [TOL]
 * Replays the run: init(q0, v0), then per row command(q_d, v_d, a_d, q, v, a), compared
 * with the row's tau and d_hat, and commit(the row's tau_applied: what the drive applied), so
 * that every row checks one sampling instant. Prints the largest differences relative
 * to max(1, |value|); exit 0 when within TOL.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include "{name}.h"

#define NV {N}_NV
/* columns: k, t, q0, v0, q_d, v_d, a_d, q, v, a, tau, tau_applied, d_hat (NV each) */
#define NCOL (2 + 11 * NV)

static int read_row(FILE *f, double *row)
{{
    int j;
    for (j = 0; j < NCOL; ++j) {{
        if (fscanf(f, " %lf", &row[j]) != 1) return j == 0 ? 0 : -1;
        if (j + 1 < NCOL && fscanf(f, " ,") != 0) return -1;
    }}
    return 1;
}}

int main(int argc, char **argv)
{{
    FILE *f;
    char line[65536];
    double row[NCOL], tau[NV], dh[NV];
    double tol = argc > 2 ? atof(argv[2]) : 1e-9;
    double worst_tau = 0.0, worst_dh = 0.0;
    long rows = 0;
    int j, r, nan_seen = 0;
    {name}_state s;
    if (argc < 2) {{
        fprintf(stderr, "usage: %s {name}_golden.csv [TOL]\\n", argv[0]);
        return 2;
    }}
    f = fopen(argv[1], "r");
    if (!f || !fgets(line, sizeof line, f)) {{
        fprintf(stderr, "%s: cannot read %s\\n", argv[0], argv[1]);
        return 2;
    }}
    while ((r = read_row(f, row)) == 1) {{
        const double *q0 = row + 2, *v0 = q0 + NV, *u = v0 + NV;
        const double *tg = u + 6 * NV, *ta = tg + NV, *dg = ta + NV;
        if (rows == 0) {name}_init(&s, q0, v0);
        {name}_command(&s, u, u + NV, u + 2 * NV, u + 3 * NV, u + 4 * NV, u + 5 * NV, tau);
        {name}_estimate(&s, dh);
        {name}_commit(&s, ta);  /* replay: the torque the run applied */
        for (j = 0; j < NV; ++j) {{
            double e = fabs(tau[j] - tg[j]) / (fabs(tg[j]) > 1.0 ? fabs(tg[j]) : 1.0);
            double g = fabs(dh[j] - dg[j]) / (fabs(dg[j]) > 1.0 ? fabs(dg[j]) : 1.0);
            if (e != e || g != g) nan_seen = 1;
            if (e > worst_tau) worst_tau = e;
            if (g > worst_dh) worst_dh = g;
        }}
        ++rows;
    }}
    fclose(f);
    if (r < 0 || rows == 0) {{
        fprintf(stderr, "%s: malformed row %ld in %s\\n", argv[0], rows + 1, argv[1]);
        return 2;
    }}
    printf("rows %ld max_rel_tau %.3e max_rel_d_hat %.3e tol %.1e%s\\n", rows, worst_tau,
           worst_dh, tol, nan_seen ? " NaN" : "");
    return worst_tau <= tol && worst_dh <= tol && !nan_seen ? 0 : 1;
}}
"""
