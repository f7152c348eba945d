"""C99 sources of the exported controllers: faithful translations of the numba kernels.

Each kernel body below is the line-by-line translation of its Python source (named in the comment
above it). Index names (``P_*`` parameters, ``S_*`` state) are *not* hard-coded here: the exporter
generates their values from the constants of the Python module at export time, so that the C code
follows the packed layouts of ``controllers/aismc.py``, ``pid.py`` and ``smc.py``.

Rules kept by the translation so that C and numba agree to the last bit on one machine: the same
operations in the same order and association (C and Python both evaluate ``a * b * c`` as
``(a * b) * c``), no fused multiply-add (compile with ``-ffp-contract=off``), ``double`` throughout,
and the same libm calls (``sqrt`` is correctly rounded; ``tanh`` is only used with switching="tanh").
"""

from __future__ import annotations

# ------------------------------------------------------------------------------------------------
# shared helpers (static inline: an unused one costs nothing and raises no warning)
# ------------------------------------------------------------------------------------------------
HELPERS = r"""
/* controllers/_common.py: clip */
static inline double clip(double v, double lo, double hi)
{
    if (v < lo) return lo;
    if (v > hi) return hi;
    return v;
}

/* controllers/_common.py: ref_derivatives (NaN r_dot / r_ddot = not given: backward differences) */
static inline void ref_derivatives(double *s, int i0, double r, double r_dot, double r_ddot, double dt,
                                   double *rd_out, double *rdd_out)
{
    double n = s[i0 + 2];
    double rd, rdd;
    if (isnan(r_dot)) rd = (n >= 1.0) ? (r - s[i0]) / dt : 0.0;
    else rd = r_dot;
    if (isnan(r_ddot)) rdd = (n >= 2.0) ? (rd - s[i0 + 1]) / dt : 0.0;
    else rdd = r_ddot;
    s[i0] = r;
    s[i0 + 1] = rd;
    s[i0 + 2] = n + 1.0;
    *rd_out = rd;
    *rdd_out = rdd;
}

/* observers/_kernels.py: hgo_start, hgo_update */
static inline void hgo_start(double *s, int i0, double y)
{
    s[i0] = y;
    s[i0 + 1] = 0.0;
}

static inline double hgo_update(double *s, int i0, double y, double p_o, double dt, double method)
{
    double x1 = s[i0];
    double x2 = s[i0 + 1];
    if (method == 0.0) {
        double nu = y - x1;
        s[i0] = x1 + dt * (x2 + 2.0 * p_o * nu);
        x2 = x2 + dt * p_o * p_o * nu;
    } else {
        double lam = 1.0 - p_o * dt;
        double alpha = 1.0 - lam * lam;
        double beta = (1.0 - lam) * (1.0 - lam);
        double x1m = x1 + dt * x2;
        double nu = y - x1m;
        s[i0] = x1m + alpha * nu;
        x2 = x2 + beta / dt * nu;
    }
    s[i0 + 1] = x2;
    return x2;
}

/* observers/_kernels.py: levant_start, levant_update */
static inline void levant_start(double *s, int i0, double y)
{
    s[i0] = y;
    s[i0 + 1] = 0.0;
}

static inline double levant_update(double *s, int i0, double y, double L, double lam1, double lam0, double dt)
{
    double z0 = s[i0];
    double z1 = s[i0 + 1];
    double err = z0 - y;
    double sg = (err > 0.0) ? 1.0 : ((err < 0.0) ? -1.0 : 0.0);
    s[i0] = z0 + dt * (-lam1 * sqrt(L * fabs(err)) * sg + z1);
    z1 = z1 - dt * lam0 * L * sg;
    s[i0 + 1] = z1;
    return z1;
}

/* observers/_kernels.py: dual_observer_update (semi-implicit Euler + projection) */
static inline void dual_observer_update(double *s, int i0, double v_hat, double sv, double sigma0, double sigma1,
                                        double l0, double l1, double z_bound, double dt)
{
    double av = fabs(v_hat);
    double den = 1.0 + dt * sigma1 * av;
    double z0 = (s[i0] + dt * (sigma0 * v_hat - l0 * sv)) / den;
    double z1 = (s[i0 + 1] + dt * (sigma0 * v_hat + l1 * av * sv)) / den;
    if (z0 > z_bound) z0 = z_bound;
    else if (z0 < -z_bound) z0 = -z_bound;
    if (z1 > z_bound) z1 = z_bound;
    else if (z1 < -z_bound) z1 = -z_bound;
    s[i0] = z0;
    s[i0 + 1] = z1;
}

/* observers/_kernels.py: hysteresis_force */
static inline double hysteresis_force(double z0, double z1, double v_hat, double beta0, double beta1, double sigma1)
{
    return beta0 * z0 - beta1 * sigma1 * fabs(v_hat) * z1;
}

/* models/hysteresis/_kernels.py: pi_step (Prandtl-Ishlinskii operator, play states updated in place) */
static inline double pi_step(double p0, const double *weights, const double *thresholds, double *states, int n,
                             double w)
{
    double out = p0 * w;
    int i;
    for (i = 0; i < n; ++i) {
        double r = thresholds[i];
        double s = states[i];
        double lo = w - r;
        double hi = w + r;
        if (s < lo) s = lo;
        else if (s > hi) s = hi;
        states[i] = s;
        out += weights[i] * s;
    }
    return out;
}
"""

# ------------------------------------------------------------------------------------------------
# kernel bodies: the code between "const double *p = ...; double *s = ...;" and the closing brace
# ------------------------------------------------------------------------------------------------
#: controllers/pid.py: pid_step
PID_BODY = r"""
    double dt = p[P_DT];
    double rd, rdd, e, sat, wf, u, us;
    if (!isfinite(y) || !isfinite(r)) {
        /* safe action: hold the last output (u_safe before the first valid sample) */
        return s[S_UP];
    }
    ref_derivatives(s, S_R0, r, r_dot, r_ddot, dt, &rd, &rdd);
    e = r - y;
    if (s[S_N] == 0.0) s[S_EP] = e;
    sat = s[S_SAT];
    if (!(p[P_AW] > 0.0 && ((sat > 0.0 && e > 0.0) || (sat < 0.0 && e < 0.0)))) s[S_I] += dt * e;
    wf = p[P_WF];
    s[S_D] = (s[S_D] + wf * (e - s[S_EP])) / (1.0 + wf * dt);
    s[S_EP] = e;
    u = p[P_KP] * e + p[P_KI] * s[S_I] + p[P_KD] * s[S_D];
    if (p[P_FF] > 0.0) {
        double r2 = r * r;
        double psi = r * (p[P_P1] + r2 * (p[P_P3] + r2 * p[P_P5]));
        u += (p[P_M] * rdd + p[P_C] * rd + p[P_K] * r + psi) / p[P_GU];
    }
    us = clip(u, p[P_UMIN], p[P_UMAX]);
    s[S_SAT] = (u > p[P_UMAX]) ? 1.0 : ((u < p[P_UMIN]) ? -1.0 : 0.0);
    s[S_UP] = us;
    s[S_N] += 1.0;
    return us;
"""

#: controllers/aismc.py: aismc_step (METHOD §4 steps 1-12)
AISMC_BODY = r"""
    double dt, m, gu, a, K, Kb, k1, k2, v0, v1, q, sw, tp, yc, y2, psi, z0c, fz, u, us, vh, rd, rdd, e1, e2, sv;
    int first;
    long k;
    if (!(isfinite(y) && isfinite(r))) return s[S_USP];
    dt = p[P_DT];
    first = s[S_N] == 0.0;
    /* 1. measure (optional notch, Tustin biquad in transposed direct form II) */
    if (p[P_NOTCH] > 0.0) {
        double yf;
        if (first) {
            s[S_W1] = (p[P_NB1] - p[P_NA1] + p[P_NB2] - p[P_NA2]) * y;
            s[S_W2] = (p[P_NB2] - p[P_NA2]) * y;
        }
        yf = p[P_NB0] * y + s[S_W1];
        s[S_W1] = p[P_NB1] * y - p[P_NA1] * yf + s[S_W2];
        s[S_W2] = p[P_NB2] * y - p[P_NA2] * yf;
        y = yf;
    }
    /* 2. velocity observer */
    if (p[P_VEL] == 0.0) {
        if (first) hgo_start(s, S_X1, y);
        vh = hgo_update(s, S_X1, y, p[P_PO], dt, p[P_HGOM]);
    } else {
        if (first) levant_start(s, S_X1, y);
        vh = levant_update(s, S_X1, y, p[P_LL], p[P_LAM1], p[P_LAM0], dt);
    }
    /* 3. reference */
    ref_derivatives(s, S_R0, r, r_dot, r_ddot, dt, &rd, &rdd);
    if (p[P_NP] > 0.0) {
        double h = p[P_NP] * dt;
        r = r + h * rd + 0.5 * h * h * rdd;
        rd = rd + h * rdd;
    }
    /* 4. errors */
    e1 = y - r;
    e2 = vh - rd;
    m = p[P_M];
    gu = p[P_GU];
    /* 5. ISM integral (causal forward rectangle with the saturation deficit) and s */
    if (first) {
        s[S_E20] = e2;
        s[S_I] = 0.0;
    } else {
        double deficit = (p[P_AW] > 0.0) ? (s[S_USP] - s[S_UP]) : 0.0;
        s[S_I] += dt * (s[S_V0P] + gu / m * deficit);
    }
    sv = e2 - s[S_E20] - s[S_I];
    /* 6. dual observer */
    dual_observer_update(s, S_Z0, vh, sv, p[P_S0], p[P_S1], p[P_L0], p[P_L1], p[P_ZB], dt);
    /* 7. adaptation (frozen while saturated) */
    a = p[P_A];
    K = s[S_KH];
    if (s[S_SAT] == 0.0) {
        double asv = fabs(sv);
        double eps_s = p[P_RHO] * K / a;
        if (p[P_LAW] == 0.0) {
            if (K > p[P_MU]) {
                if (asv > eps_s) K += dt * p[P_GAM] * asv;
                else if (asv < eps_s) K -= dt * p[P_GAM] * asv;
            } else {
                K += dt * p[P_MUBAR];
            }
        } else {
            double dk = 0.0;
            if (p[P_DZ] == 0.0 || asv > eps_s) dk = p[P_GAM] * asv;
            dk -= p[P_GSIG] * (K - p[P_KSIG]);
            K += dt * dk;
        }
        if (K < p[P_MU]) K = p[P_MU];
        else if (K > p[P_KMAX]) K = p[P_KMAX];
        s[S_KH] = K;
    }
    /* 8. nominal control (fixed-time gain table while k < n_table, then LQR) */
    k = (long)s[S_N];
    if (p[P_MODE] > 0.0 && k < (long)p[P_NTAB]) {
        k1 = p[P_TAB + 2 * k];
        k2 = p[P_TAB + 2 * k + 1];
    } else {
        k1 = p[P_K1];
        k2 = p[P_K2];
    }
    v0 = -(k1 * e1 + k2 * e2);
    /* 9. robust part; transient layer K_hat + a tau_v |v0| (at most K_max) */
    Kb = K;
    if (p[P_TAUV] > 0.0) {
        Kb = K + a * p[P_TAUV] * fabs(v0);
        if (Kb > p[P_KMAX]) Kb = (p[P_KMAX] > K) ? p[P_KMAX] : K;
    }
    q = sv * a / Kb;
    if (p[P_SW] == 0.0) sw = (q > 1.0) ? 1.0 : ((q < -1.0) ? -1.0 : q);
    else sw = tanh(q);
    v1 = -Kb * sw;
    /* 10. Eq. (7), stiffness and hysteresis terms at the state predicted tau_p ahead */
    tp = p[P_TAUP];
    yc = y + tp * vh;
    y2 = yc * yc;
    psi = yc * (p[P_P1] + y2 * (p[P_P3] + y2 * p[P_P5]));
    z0c = s[S_Z0];
    if (tp > 0.0) z0c += tp * (p[P_S0] * vh - p[P_S1] * fabs(vh) * z0c);
    fz = hysteresis_force(z0c, s[S_Z1], vh, p[P_B0], p[P_B1], p[P_S1]);
    u = (m * (rdd + v0 + v1) + p[P_C] * vh + p[P_K] * yc + psi + fz) / gu;
    /* 11. saturation */
    if (u > p[P_UMAX]) {
        us = p[P_UMAX];
        s[S_SAT] = 1.0;
    } else if (u < p[P_UMIN]) {
        us = p[P_UMIN];
        s[S_SAT] = -1.0;
    } else if (u == u) {
        us = u;
        s[S_SAT] = 0.0;
    } else { /* non-finite intermediate (only for absurd inputs): safe action */
        us = s[S_USP];
        u = us;
        s[S_SAT] = 0.0;
    }
    s[S_V0P] = v0;
    s[S_UP] = u;
    s[S_USP] = us;
    s[S_SV] = sv;
    s[S_V1] = v1;
    s[S_E1] = e1;
    s[S_N] = (double)k + 1.0;
    /* 12. output */
    return us;
"""

#: controllers/smc.py: _smc_linear + _finish (shared by smc_step and smc_pi_step)
SMC_HELPERS = r"""
/* controllers/smc.py: _smc_linear, B2's 'linear' output w_c [V] before saturation */
static inline double smc_linear(const double *p, double *s, double y, double r, double r_dot, double r_ddot)
{
    double dt = p[P_DT];
    double rd, rdd, x2, e, ed, sat, l1, l0, sv, phi, sw, v, y2, psi, w;
    ref_derivatives(s, S_R0, r, r_dot, r_ddot, dt, &rd, &rdd);
    if (s[S_N] == 0.0) hgo_start(s, S_X1, y);
    x2 = hgo_update(s, S_X1, y, p[P_PO], dt, p[P_HM]);
    e = y - r;
    ed = x2 - rd;
    sat = s[S_SAT];
    /* conditional integration: do not integrate an error that pushes further into the active limit */
    if (!(p[P_AW] > 0.0 && ((sat > 0.0 && e < 0.0) || (sat < 0.0 && e > 0.0)))) s[S_I] += dt * e;
    l1 = p[P_L1];
    l0 = p[P_L0];
    sv = ed + l1 * e + l0 * s[S_I];
    s[S_S] = sv;
    phi = p[P_PHI];
    if (phi > 0.0) sw = clip(sv / phi, -1.0, 1.0);
    else sw = (sv > 0.0) ? 1.0 : ((sv < 0.0) ? -1.0 : 0.0);
    v = rdd - l1 * ed - l0 * e - p[P_K] * sw;
    y2 = y * y;
    psi = y * (p[P_P1] + y2 * (p[P_P3] + y2 * p[P_P5]));
    w = (p[P_M] * v + p[P_C] * x2 + p[P_KS] * y + psi) / p[P_GU];
    s[S_WC] = w;
    return w;
}

/* controllers/smc.py: _finish */
static inline double smc_finish(const double *p, double *s, double u)
{
    double us = clip(u, p[P_UMIN], p[P_UMAX]);
    s[S_SAT] = (u > p[P_UMAX]) ? 1.0 : ((u < p[P_UMIN]) ? -1.0 : 0.0);
    s[S_UP] = us;
    s[S_N] += 1.0;
    return us;
}
"""

#: controllers/smc.py: smc_step
SMC_BODY = r"""
    if (!isfinite(y) || !isfinite(r)) return s[S_UP];
    return smc_finish(p, s, smc_linear(p, s, y, r, r_dot, r_ddot));
"""

#: controllers/smc.py: smc_pi_step
SMC_PI_BODY = r"""
    double w, u;
    int n;
    if (!isfinite(y) || !isfinite(r)) return s[S_UP];
    w = smc_linear(p, s, y, r, r_dot, r_ddot);
    n = (int)p[P_PI_N];
    u = pi_step(p[P_PI_P0], &p[PI_W0], &p[PI_W0 + n], &s[S_PLAY0], n, w);
    return smc_finish(p, s, u + p[P_PI_OFF]);
"""

# ------------------------------------------------------------------------------------------------
# file templates ($-placeholders, string.Template)
# ------------------------------------------------------------------------------------------------
HEADER = r"""/* ${name}.h -- ${kind} controller exported by piezostage ${version}
 *
 * Self-contained C99: no dynamic allocation, no libc beyond <math.h> (in ${name}.c), double throughout.
 * Compile:   cc -O2 -std=c99 -ffp-contract=off -c ${name}.c      (link with -lm)
 * Call once per control period T_s = ${NAME}_DT s, right after sampling y:
 *     static ${name}_state st;           ${name}_reset(&st);        (at start-up)
 *     u = ${name}_step(&st, y_m, r_m, r_dot, r_ddot);               (every period)
 * then write u to the DAC (it acts from the next period on: METHOD §4 timing).
 *
 * Units (SI) at this boundary:
 *   y_m     measured displacement [m]
 *   r_m     reference displacement [m]
 *   r_dot   reference velocity [m/s],       NAN = not given (backward difference of r_m samples)
 *   r_ddot  reference acceleration [m/s^2], NAN = not given (backward difference of the velocity)
 *   return  DAC voltage [V], already clipped to [${u_min}, ${u_max}] V
 * A non-finite y_m (or r_m) returns the last output voltage (u_safe = ${u_safe} V before the first
 * valid sample) and leaves the state untouched, exactly like the Python kernel.
 * -ffp-contract=off keeps the arithmetic identical to the Python/numba kernel (no fused multiply-add).
 *
 * Design (packed into ${NAME}_PARAMS in ${name}.c):
${design}
 */
#ifndef ${NAME}_H
#define ${NAME}_H

#ifdef __cplusplus
extern "C" {
#endif

#define ${NAME}_FS ${fs}                 /* sampling rate [Hz] */
#define ${NAME}_DT ${dt}                 /* sample period [s] */
#define ${NAME}_N_PARAMS ${n_params}
#define ${NAME}_N_STATE ${n_state}
#define ${NAME}_N_MONITORS ${n_mon}

/* the controller's whole state (layout of the Python kernel's state vector) */
typedef struct {
    double s[${NAME}_N_STATE];
} ${name}_state;

/* monitored quantities (read with ${name}_monitor) */
enum {
${mon_enum}
};

/* return to the initial state (identical runs after every reset) */
void ${name}_reset(${name}_state *st);

/* one control period: see the units above; returns the DAC voltage [V] */
double ${name}_step(${name}_state *st, double y_m, double r_m, double r_dot, double r_ddot);

/* current value of monitor `which` (${NAME}_MON_*), NAN for an unknown index */
double ${name}_monitor(const ${name}_state *st, int which);

/* name of monitor `which` ("" for an unknown index) */
const char *${name}_monitor_name(int which);

/* ${NAME}_N_STATE, for bindings that cannot read the macro */
int ${name}_n_state(void);

#ifdef __cplusplus
}
#endif

#endif /* ${NAME}_H */
"""

SOURCE = r"""/* ${name}.c -- ${kind} controller exported by piezostage ${version} (see ${name}.h) */
#include <math.h>

#include "${name}.h"

/* packed parameters (layout of the Python kernel ${kernel}) */
enum {
${p_enum}
};
/* state vector */
enum {
${s_enum}
};

static const double ${NAME}_PARAMS[${NAME}_N_PARAMS] = {
${params}
};

static const double ${NAME}_STATE0[${NAME}_N_STATE] = {
${state0}
};

static const int ${NAME}_MON_INDEX[${NAME}_N_MONITORS > 0 ? ${NAME}_N_MONITORS : 1] = {${mon_index}};
static const char *const ${NAME}_MON_NAME[${NAME}_N_MONITORS > 0 ? ${NAME}_N_MONITORS : 1] = {${mon_names}};
${helpers}
void ${name}_reset(${name}_state *st)
{
    int i;
    for (i = 0; i < ${NAME}_N_STATE; ++i) st->s[i] = ${NAME}_STATE0[i];
}

double ${name}_step(${name}_state *st, double y, double r, double r_dot, double r_ddot)
{
    const double *p = ${NAME}_PARAMS;
    double *s = st->s;
${body}}

double ${name}_monitor(const ${name}_state *st, int which)
{
    if (which < 0 || which >= ${NAME}_N_MONITORS) return NAN;
    return st->s[${NAME}_MON_INDEX[which]];
}

const char *${name}_monitor_name(int which)
{
    if (which < 0 || which >= ${NAME}_N_MONITORS) return "";
    return ${NAME}_MON_NAME[which];
}

int ${name}_n_state(void)
{
    return ${NAME}_N_STATE;
}
"""

#: batch runner compiled next to the export for verification and timing only (not exported)
BATCH = r"""/* ${name}_batch.c -- verification harness for ${name}.c (not part of the export) */
#include "${name}.h"

/* run n periods; u[k] output, mon[k * n_mon + j] = monitor j after period k (when mon != 0) */
void ${name}_run(${name}_state *st, const double *y, const double *r, const double *r_dot,
                 const double *r_ddot, long n, double *u, double *mon)
{
    long k;
    int j;
    for (k = 0; k < n; ++k) {
        u[k] = ${name}_step(st, y[k], r[k], r_dot[k], r_ddot[k]);
        if (mon)
            for (j = 0; j < ${NAME}_N_MONITORS; ++j) mon[k * ${NAME}_N_MONITORS + j] = ${name}_monitor(st, j);
    }
}
"""
