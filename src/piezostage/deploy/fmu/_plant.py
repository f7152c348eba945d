"""The plant FMU: one axis of ``simulate``'s plant (the twin, a Stage, StageParams or an identified stage model).

The C is generated from the simulator's own numba kernels by :func:`~piezostage.controllers._translate.translate_functions`:
the input chain (saturation, DAC quantisation, delay line, slew limit: ``simulation._kernels._input_chain``;
input-side play operators: ``models._kernels.input_hysteresis``),
the RK4 integrator with its substeps over Eq. (6) and the realism items (``models._kernels.rk4_axis``
and ``plant_deriv``), the sensor (lag, ``sensor_out``) and the ADC quantisation (``quantize``); the
plant row and the state at rest are packed by the simulator's own Python (``pack_plant``,
``initial_state``). Only the glue -- the order of the loop body of ``simulate`` -- and the noise
generator are written here.

Variables: input ``u`` [V] (the controller's command at t_k) and ``f_ext`` [N] (an external force,
e.g. from another axis); outputs ``y`` [m] (measured: sensor + noise + ADC), ``x`` [m] (true
displacement at the sensor point), ``u_dac`` [V] (the voltage held over the last step, after the
input chain) and ``state.*`` (the nine plant states); parameters ``seed`` and ``noise_rms`` [m]
(settable before initialisation), the true plant parameters and the realism items (read-only).

Each ``fmi2DoStep(t_k, 1/fs)`` is one period of ``simulate``'s loop after the controller: the input
chain on u_k, ``substeps`` RK4 steps over [t_k, t_k+1), then y(t_k+1) sampled. With noise_rms = 0
the FMU reproduces ``simulate`` bit for bit. The noise is white Gaussian of RMS noise_rms from
xoshiro256** seeded by ``seed`` (splitmix64) and Marsaglia's polar method: the same statistics as
``simulate``'s numpy generator, not the same draws. Cross-coupling between axes is not in a one-axis
FMU (couple two plant FMUs through ``f_ext``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ...errors import ParameterError
from ...models import _kernels as PK
from ...models.params import StageParams
from ...models.twin import AXES, Realism, Stage
from ...controllers._translate import c_literal, translate_functions
from ._package import Var, build_fmu, dataclass_vars

__all__ = ["export_plant_fmu", "plant_stage"]

_STATE_UNITS = {"x": "m", "v": "m/s", "z": "m", "q": "m", "qd": "m/s", "ua": "V", "ys": "m", "c1": "m", "c2": "m"}
_STATE_DOC = {"x": "platform displacement", "v": "platform velocity", "z": "hysteresis (Bouc-Wen) state",
              "q": "second-mode displacement", "qd": "second-mode velocity", "ua": "amplifier output (lag state)",
              "ys": "sensor output (lag state)", "c1": "creep element 1", "c2": "creep element 2"}

_RNG = r"""
/* white Gaussian noise: xoshiro256** (Blackman & Vigna) seeded by splitmix64, Marsaglia's polar method */
static unsigned long long splitmix64(unsigned long long *x)
{
    unsigned long long z = (*x += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}

static unsigned long long rotl(unsigned long long x, int k) { return (x << k) | (x >> (64 - k)); }

static double uniform01(model_data *m)  /* in [0, 1), 53 random bits */
{
    unsigned long long *s = m->rng;
    const unsigned long long r = rotl(s[1] * 5ULL, 7) * 9ULL, t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return (double)(r >> 11) * (1.0 / 9007199254740992.0);
}

static double gauss(model_data *m)
{
    double a, b, q, f;
    if (m->has_spare) {
        m->has_spare = 0;
        return m->spare;
    }
    do {
        a = 2.0 * uniform01(m) - 1.0;
        b = 2.0 * uniform01(m) - 1.0;
        q = a * a + b * b;
    } while (q >= 1.0 || q == 0.0);
    f = sqrt(-2.0 * log(q) / q);
    m->spare = b * f;
    m->has_spare = 1;
    return a * f;
}

static void seed_rng(model_data *m, unsigned long long seed)
{
    int j;
    for (j = 0; j < 4; ++j) m->rng[j] = splitmix64(&seed);
    m->has_spare = 0;
}

/* the noise of one sample [m] (exactly 0.0 when noise_rms = 0, as in simulate) */
static double noise(model_data *m)
{
    return m->r[VR_NOISE_RMS] > 0.0 ? m->r[VR_NOISE_RMS] * gauss(m) : 0.0;
}

static void outputs(model_data *m)
{
    int j;
    m->r[VR_Y] = ${quantize}(${sensor_out}(PLANT_P, m->xs) + noise(m), PLANT_P[P_ADC_LSB]);
    m->r[VR_X] = ${x_true}(m->xs);
    for (j = 0; j < N_PLANT_X; ++j) m->r[VR_STATE_X + j] = m->xs[j];
}
"""

_INIT = r"""    int j;
    if (m->i[VR_SEED] < 0) {
        snprintf(msg, n, "parameter seed must be >= 0, got %d", m->i[VR_SEED]);
        return 1;
    }
    if (!(m->r[VR_NOISE_RMS] >= 0.0 && isfinite(m->r[VR_NOISE_RMS]))) {
        snprintf(msg, n, "parameter noise_rms must be a finite number >= 0 [m], got %g", m->r[VR_NOISE_RMS]);
        return 1;
    }
    for (j = 0; j < N_PLANT_X; ++j) m->xs[j] = PLANT_X0[j];
    for (j = 0; j < N_INPUT_S; ++j) m->buf[j] = PLANT_U_INIT;  /* delay line and play operators at rest */
    m->hold = PLANT_U_INIT;
    m->k = 0;
    m->r[VR_U_DAC] = PLANT_U_INIT;
    seed_rng(m, (unsigned long long)m->i[VR_SEED]);
    outputs(m);"""

_STEP = r"""    int j;
    const double u = m->r[VR_U];
    if (!isfinite(u)) {
        snprintf(msg, n, "input u is not finite (%g V)", u);
        return 1;
    }
    if (!isfinite(m->r[VR_F_EXT])) {
        snprintf(msg, n, "input f_ext is not finite (%g N)", m->r[VR_F_EXT]);
        return 1;
    }
    /* simulate's loop body after the controller: input chain, RK4 substeps, then the next sample */
    m->hold = ${input_chain}(PLANT_P, u, m->k, m->buf, m->hold, MODEL_DT);
    m->r[VR_U_DAC] = m->hold;
    ${rk4_axis}(PLANT_P, m->xs, ${input_hysteresis}(PLANT_P, m->hold, m->buf), m->r[VR_F_EXT], PLANT_H,
                PLANT_SUBSTEPS);
    for (j = 0; j < N_PLANT_X; ++j)
        if (!isfinite(m->xs[j])) {
            snprintf(msg, n, "%s", "the plant state became non-finite");
            return 1;
        }
    if (fabs(m->xs[0]) > PLANT_X_LIMIT) {
        snprintf(msg, n, "the plant diverged (|x| = %g m beyond %g m)", fabs(m->xs[0]), PLANT_X_LIMIT);
        return 1;
    }
    m->k += 1;
    outputs(m);"""


def plant_stage(plant, *, ideal: bool = False) -> tuple[Stage, str]:
    """(Stage, label) of ``plant``: "twin", a :class:`Stage`, :class:`StageParams` (ideal realism, as
    ``simulate``), an :class:`~piezostage.identification.IdentifiedModel` with stage parameters or the path
    of its MODEL.json (the twin's realism items without parameter mismatch: the model is the truth, its
    noise level where it has one). ``ideal``: no realism items at all."""
    from ...identification.model import IdentifiedModel, load_model
    from ...models.twin import digital_twin

    if isinstance(plant, str) and plant == "twin":
        st, label = digital_twin(), "digital twin"
    elif isinstance(plant, Stage):
        st, label = plant, plant.name
    elif isinstance(plant, StageParams):
        st, label = Stage(x=plant, y=plant, z=plant, realism=Realism.ideal(), name="user-params"), "user parameters"
    else:
        model = plant
        if isinstance(plant, (str, Path)):
            path = Path(plant)
            if not path.is_file():
                raise ParameterError(f"plant {str(plant)!r} is neither 'twin' nor an existing MODEL.json")
            model = load_model(path)
        if not isinstance(model, IdentifiedModel):
            raise ParameterError(f"plant must be 'twin', a Stage, StageParams, an IdentifiedModel or a MODEL.json "
                                 f"path, got {type(plant).__name__}")
        if not isinstance(model.params, StageParams):
            raise ParameterError(f"the plant FMU integrates the stage model of simulate (Eq. 6): model family "
                                 f"{model.family!r} has no stage parameters; identify an 'hfm' or 'linear' model")
        realism = Realism(mismatch=None)
        if model.noise_rms > 0:
            realism = realism.replace(noise_rms=float(model.noise_rms))
        p = model.params
        st, label = Stage(x=p, y=p, z=p, realism=realism, name=f"model:{model.family}"), f"identified {model.family} model"
    if ideal:
        st = st.replace(realism=Realism.ideal())
    return st, label


def export_plant_fmu(plant, path, *, fs: float = 20e3, substeps: int | None = None, axis: str = "x",
                     seed: int = 0, ideal: bool = False, identifier: str = "piezo_stage", cc: str | None = None):
    """Write the FMI 2.0 co-simulation FMU of one axis of ``plant`` (see :func:`plant_stage`) to ``path``
    (``.fmu``, atomically) at the fixed step 1/``fs`` [Hz] with ``substeps`` RK4 steps per period
    (default: ``simulate``'s); ``seed``: the default of the seed parameter. Returns an FMUExport."""
    from ..._validation import integer
    from ...simulation.engine import DEFAULT_SUBSTEPS, X_LIMIT, _timing, check_rate, initial_state

    stage, label = plant_stage(plant, ideal=ideal)
    if axis not in AXES:
        raise ParameterError(f"axis must be one of 'x', 'y', 'z', got {axis!r}")
    fs, substeps, dt, _ = _timing(1.0, fs, DEFAULT_SUBSTEPS if substeps is None else substeps)
    seed = integer("seed", seed, low=0, high=2 ** 31 - 1)
    true = stage.true_params(axis)
    row = PK.pack_plant(true, stage.realism)
    check_rate(fs, substeps, [row])
    u_init = float(true.u_min)
    x0 = initial_state(row[None, :], np.array([u_init]))[0]
    text, names = translate_functions([
        (_input_chain_kernel(), ("array", "float", "int", "array", "float", "float")),
        (PK.input_hysteresis, ("array", "float", "array")),
        (PK.rk4_axis, ("array", "array", "float", "float", "float", "int")),
        (PK.sensor_out, ("array", "array")), (PK.quantize, ("float", "float")), (PK.x_true, ("array",))])
    consts = "\n".join(f"#define {k} {getattr(PK, k)}" for k in ("N_PLANT_X", "N_INPUT_S", "P_ADC_LSB"))
    arr = lambda a: ", ".join(c_literal(v) for v in a)  # noqa: E731
    top = "\n".join([
        consts,
        f"#define PLANT_SUBSTEPS {substeps}LL",
        f"#define PLANT_H {c_literal(dt / substeps)}   /* RK4 step dt / substeps [s] */",
        f"#define PLANT_U_INIT {c_literal(u_init)}   /* the held voltage before the first step [V] */",
        f"#define PLANT_X_LIMIT {c_literal(X_LIMIT)}   /* |x| beyond this: diverged [m] */",
        f"/* the packed plant row (models._kernels.pack_plant: {stage.name}, axis {axis}) */",
        f"static const double PLANT_P[{row.size}] = {{{arr(row)}}};",
        f"/* the state at rest (simulation.engine.initial_state): {', '.join(PK.STATE_NAMES)} */",
        f"static const double PLANT_X0[N_PLANT_X] = {{{arr(x0)}}};",
        "",
        "/* ---- generated from the simulator's numba kernels (controllers._translate) ---- */",
        text,
        "/* ---- end of the generated code ---- */",
        _template(_RNG, names)])
    variables = [
        Var("u", "Real", "input", "discrete", u_init, "commanded DAC voltage u(t_k), held over [t_k, t_k+1) after the "
            "input chain", "V"),
        Var("f_ext", "Real", "input", "discrete", 0.0, "external force on the axis over [t_k, t_k+1)", "N"),
        Var("y", "Real", "output", "discrete", 0.0, "measured displacement y(t_k): sensor + noise + ADC", "m"),
        Var("x", "Real", "output", "continuous", 0.0, "true displacement at the sensor point x(t_k)", "m"),
        Var("u_dac", "Real", "output", "discrete", u_init, "voltage held over the last step (after saturation, DAC, "
            "delay and slew)", "V"),
        *[Var(f"state.{n}", "Real", "output", "continuous", float(x0[j]), _STATE_DOC[n], _STATE_UNITS[n])
          for j, n in enumerate(PK.STATE_NAMES)],
        Var("seed", "Integer", "parameter", "fixed", seed, "seed of the sensor noise (>= 0)"),
        Var("noise_rms", "Real", "parameter", "fixed", float(stage.realism.noise_rms),
            "white sensor noise, RMS (0 = off: bit-identical with simulate)", "m"),
        Var("fs", "Real", "calculatedParameter", "fixed", fs, "sampling rate (communication step 1/fs)", "Hz"),
        Var("substeps", "Integer", "calculatedParameter", "fixed", substeps, "RK4 steps per period"),
        Var("axis", "String", "calculatedParameter", "fixed", axis, "stage axis"),
        *dataclass_vars(true, "plant."),
        *[v for v in dataclass_vars(stage.realism, "realism.") if v.name != "realism.noise_rms"],
    ]
    return build_fmu(path, identifier=identifier, model_name=f"piezostage stage ({label}, axis {axis})",
                     description=f"piezo stage, {label}, axis {axis}, at fs = {fs:g} Hz: u [V] -> y, x [m] "
                                 "(piezostage, the plant of simulate)",
                     variables=variables, dt=dt, what=f"plant ({label}, axis {axis})", kind="plant",
                     fields=("    double xs[N_PLANT_X_];  /* the plant state */\n    double buf[N_INPUT_S_];  /* delay line, play operators */\n    double hold;\n    long long k;\n"
                             "    unsigned long long rng[4];\n    int has_spare;\n    double spare;").replace(
                                 "N_PLANT_X_", str(PK.N_PLANT_X)).replace("N_INPUT_S_", str(PK.N_INPUT_S)),
                     top=top, init=_INIT, step=_template(_STEP, names), cc=cc)


def _input_chain_kernel():
    from ...simulation._kernels import _input_chain

    return _input_chain


def _template(text: str, names: dict) -> str:
    from string import Template

    return Template(text).substitute({k.lstrip("_"): v for k, v in names.items()})


def plant_source_kind(source: str) -> str:
    """"twin" or "model" for a plant source of the CLI (a path whose JSON has the identified-model format)"""
    if source == "twin":
        return "twin"
    try:
        fmt = json.loads(Path(source).read_text()).get("format")
    except (OSError, ValueError, AttributeError, UnicodeDecodeError):
        return ""
    return "model" if fmt == "piezostage-identified-model" else ""
