"""File templates of the C export (``string.Template``, ``$``-placeholders).

The code itself is not written here: ``controllers._translate`` generates the controller's C (its layout
enums, the helper functions and ``NAME_step``) from the numba kernel's own Python source.
"""

from __future__ import annotations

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
 *   return  DAC voltage [V]${u_range}
 * A non-finite y_m (or r_m) returns the last output voltage${u_safe} and leaves the state
 * untouched, exactly like the Python kernel.
 * -ffp-contract=off keeps the arithmetic identical to the Python/numba kernel (no fused multiply-add).
 *
 * Design (packed into ${NAME}_PARAMS in ${name}.c):
${design}
 *
 * Supervisor (after the controller in every ${name}_step; packed into ${NAME}_SV_PARAMS, times in s,
 * bounds in m and V; piezostage.controllers.supervisor): once a bound is exceeded long enough it
 * trips, latched until ${name}_reset, and the output becomes its safe action;
 * ${name}_trip_cause / ${name}_trip_sample report it.
${supervisor}
 *
 * Repetitive stage (before the controller in every ${name}_step; packed into ${NAME}_RC_PARAMS;
 * piezostage.controllers.repetitive): learns the error of a reference of known period online and
 * modifies the reference the controller gets (its memory is emptied by ${name}_reset).
${repetitive}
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
#define ${NAME}_SV_N_PARAMS ${n_sv_params}
#define ${NAME}_SV_N_STATE ${n_sv_state}
#define ${NAME}_RC_N_PARAMS ${n_rc_params}
#define ${NAME}_RC_N_STATE ${n_rc_state}

/* the controller's whole state (layouts of the Python kernel's, the supervisor's and the repetitive
   stage's state vectors) */
typedef struct {
    double s[${NAME}_N_STATE];
    double sv[${NAME}_SV_N_STATE];
    double rc[${NAME}_RC_N_STATE];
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

/* sizeof(${name}_state) / sizeof(double), for bindings that allocate the state */
int ${name}_state_doubles(void);

/* why the supervisor tripped: 0 = it has not, 1 tracking error, 2 position range, 3 voltage activity,
   4 watched quantity, 5 output pinned at a voltage limit (piezostage.controllers.supervisor.TRIP_CAUSES) */
int ${name}_trip_cause(const ${name}_state *st);

/* the sample (periods since reset, from 0) of the trip, -1 when it has not tripped */
long ${name}_trip_sample(const ${name}_state *st);

#ifdef __cplusplus
}
#endif

#endif /* ${NAME}_H */
"""

SOURCE = r"""/* ${name}.c -- ${kind} controller exported by piezostage ${version} (see ${name}.h)
 *
 * Generated from the Python source of the numba kernel ${kernel} and of the helpers it calls
 * (piezostage.controllers._translate): the same operations in the same order, so that compiled with
 * -ffp-contract=off it computes the same doubles. Index names come from the kernel's layouts.
 */
#include <math.h>

#include "${name}.h"

${enums}

static const double ${NAME}_PARAMS[${NAME}_N_PARAMS] = {
${params}
};

static const double ${NAME}_STATE0[${NAME}_N_STATE] = {
${state0}
};

static const double ${NAME}_SV_PARAMS[${NAME}_SV_N_PARAMS] = {
${sv_params}
};

static const double ${NAME}_SV_STATE0[${NAME}_SV_N_STATE] = {
${sv_state0}
};

static const double ${NAME}_RC_PARAMS[${NAME}_RC_N_PARAMS] = {
${rc_params}
};

static const int ${NAME}_MON_INDEX[${NAME}_N_MONITORS > 0 ? ${NAME}_N_MONITORS : 1] = {${mon_index}};
static const char *const ${NAME}_MON_NAME[${NAME}_N_MONITORS > 0 ? ${NAME}_N_MONITORS : 1] = {${mon_names}};

${helpers}

void ${name}_reset(${name}_state *st)
{
    int i;
    for (i = 0; i < ${NAME}_N_STATE; ++i) st->s[i] = ${NAME}_STATE0[i];
    for (i = 0; i < ${NAME}_SV_N_STATE; ++i) st->sv[i] = ${NAME}_SV_STATE0[i];
    for (i = 0; i < ${NAME}_RC_N_STATE; ++i) st->rc[i] = 0.0;  /* empty memory */
}

${step}

double ${name}_step(${name}_state *st, double y_m, double r_m, double r_dot, double r_ddot)
{
    double r_c = ${name}_repeat(st, y_m, r_m, r_dot, r_ddot);  /* the reference the controller gets */
    double u = ${name}_control(st, y_m, r_c, r_dot, r_ddot);
    long long iw = (long long)${NAME}_SV_PARAMS[SVP_WATCH];  /* the watched controller state, if any */
    return ${name}_supervise(st, y_m, r_m, u, iw >= 0 ? st->s[iw] : 0.0);
}

int ${name}_trip_cause(const ${name}_state *st)
{
    return (int)st->sv[SVS_STATUS];
}

long ${name}_trip_sample(const ${name}_state *st)
{
    return (long)st->sv[SVS_KTRIP];
}

int ${name}_state_doubles(void)
{
    return (int)(sizeof(${name}_state) / sizeof(double));
}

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
