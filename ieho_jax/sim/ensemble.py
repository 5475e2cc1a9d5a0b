"""Ensembles of noise, disturbance and model realisations (docs/model.md#robust_objective).

A *realisation* is one measurement-noise key, one disturbance (pulse amplitudes and onset times
drawn uniformly from ``ranges``; each pulse keeps the width of the base disturbance, 2 s by default)
and, with model uncertainty on (the default), one plant mismatch: m_c and I_c scaled by factors
drawn in [0.8, 1.2] (payload), b by [0.98, 1.02] (tyre wear). The controller keeps the nominal g1,
g2: only the plant's dynamics see the perturbed values (docs/model.md#model_uncertainty). With
uncertainty off the factor ranges are (1, 1): every factor is exactly 1.

An ensemble of K realisations is a :class:`Realisations` whose leaves carry a leading (K,) axis;
:func:`ensemble_rollout` maps :func:`ieho_jax.sim.rollout.rollout` over that axis, so
K realisations x P candidates run as one compiled call, every candidate seeing the same K
realisations (common random numbers): ``jax.vmap`` over all K on a GPU, blocks of
realisations one after another (``lax.map``) on a CPU, where a (K, P) state costs more per
robot-step than K rollouts of P (:func:`realisations_per_block`).

Keys:

* while tuning, each generation's key (fresh every generation) draws a new ensemble;
* reports use a FIXED held-out ensemble drawn from :func:`heldout_key` (``fold_in`` of a
  constant seed: it lies on no split chain of any tuning seed), the same for every call.

Aggregates over the realisation axis (``risk``): ``"mean"``, ``"worst"`` (max: every metric
is a cost) and ``"cvar"`` (mean of the worst ``cvar_alpha`` fraction, fractional weight on the
boundary sample, Rockafellar-Uryasev; ``cvar_alpha=1`` is the mean).

Chattering (reported, never tuned) is the total variation of both wheel torques over the run,
``sum_n |τR[n+1] − τR[n]| + |τL[n+1] − τL[n]|`` (N·m).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from functools import partial
from typing import TYPE_CHECKING, Mapping, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.physics.disturbance import DisturbanceParams
from ieho_jax.sim.kernel import on_gpu, rollout_metrics
from ieho_jax.sim.rollout import METRIC_NAMES, Model, rollout, value_columns
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.settings import (
    Flag,
    build,
    check_fields,
    config_options,
    names_of,
    resolve,
    setting,
    to_config,
)

if TYPE_CHECKING:  # the traced numbers are declared by the task's settings
    from ieho_jax.sim.task import RolloutParams

DISTURBANCE_RANGE_NAMES = ("u_amp", "w_amp", "u_start", "w_start")
MODEL_RANGE_NAMES = ("m_c", "I_c", "b")  # plant parameters scaled by a drawn factor
RANGE_NAMES = DISTURBANCE_RANGE_NAMES + MODEL_RANGE_NAMES
DEFAULT_RANGES = {
    "u_amp": (2.0, 5.0),  # m/s^2
    "w_amp": (4.0, 10.0),  # rad/s^2
    "u_start": (15.0, 25.0),  # s
    "w_start": (35.0, 45.0),  # s
}
DEFAULT_MODEL_RANGES = {  # factors of the nominal values (docs/model.md#model_uncertainty)
    "m_c": (0.8, 1.2),  # payload
    "I_c": (0.8, 1.2),
    "b": (0.98, 1.02),  # tyre wear
}
NO_MODEL_RANGES = {name: (1.0, 1.0) for name in MODEL_RANGE_NAMES}
MODEL_DRAW_TAG = 1  # the factors come from fold_in(draw key, 1): noise and pulses unchanged
RISKS = ("mean", "worst", "cvar")
DEFAULT_ENSEMBLE = 8
DEFAULT_HELDOUT = 16
DEFAULT_CVAR_ALPHA = 0.2
HELDOUT_SEED = 20_260_707  # held-out realisations: fold_in(key(HELDOUT_SEED), HELDOUT_TAG)
HELDOUT_TAG = 0x524F42  # "ROB"


class Realisations(NamedTuple):
    """K realisations: typed noise keys (K,), a DisturbanceParams of (K,) arrays and the
    plant mismatch factors (K, 3) of (m_c, I_c, b)."""

    noise_keys: jax.Array
    disturbance: DisturbanceParams
    factors: jax.Array


# ----------------------------------------------------------------------------------------
# Validation (Python only, before anything compiles)


def check_ensemble(k, name: str = "ensemble") -> int:
    if isinstance(k, bool) or not isinstance(k, numbers.Integral) or int(k) < 1:
        raise ParameterError(f"{{{name}}} (number of realisations K) must be an integer >= 1, "
                             f"got {k!r}", name)
    return int(k)


def check_risk(risk, cvar_alpha) -> tuple[str, float]:
    if risk not in RISKS:
        raise ParameterError(f"unknown {{risk}} {risk!r}; choose one of {', '.join(RISKS)}",
                             "risk")
    if (isinstance(cvar_alpha, bool) or not isinstance(cvar_alpha, numbers.Real)
            or not math.isfinite(cvar_alpha) or not 0 < cvar_alpha <= 1):
        raise ParameterError(f"{{cvar_alpha}} must be a number in (0, 1], got {cvar_alpha!r}",
                             "cvar_alpha")
    return risk, float(cvar_alpha)


def check_uncertainty(uncertainty) -> bool:
    if not isinstance(uncertainty, (bool, np.bool_)):
        raise ParameterTypeError(f"{{uncertainty}} must be True or False, got {uncertainty!r}",
                                 "uncertainty")
    return bool(uncertainty)


def check_ranges(ranges, uncertainty: bool = True) -> tuple:
    """None | {name: (lo, hi)} -> hashable ((name, lo, hi), ...) in RANGE_NAMES order.

    uncertainty: model uncertainty on (factor ranges default to docs/model.md#model_uncertainty) or
    off (factor ranges (1, 1); giving another factor range is then an error).
    """
    uncertainty = check_uncertainty(uncertainty)
    if isinstance(ranges, tuple) and all(isinstance(r, tuple) and len(r) == 3 for r in ranges):
        ranges = {name: (lo, hi) for name, lo, hi in ranges}  # already checked: the held form
    merged = {**DEFAULT_RANGES, **(DEFAULT_MODEL_RANGES if uncertainty else NO_MODEL_RANGES)}
    if ranges is not None:
        if not isinstance(ranges, Mapping):
            raise ParameterTypeError(f"{{ranges}} must be a dict {{name: (lo, hi)}} or None, got "
                                     f"{ranges!r}", "ranges")
        unknown = sorted(set(ranges) - set(RANGE_NAMES))
        if unknown:
            raise ParameterError(f"unknown range(s) {', '.join(unknown)}; valid: "
                             f"{', '.join(RANGE_NAMES)}", "ranges")
        if not uncertainty:
            given = [n for n in MODEL_RANGE_NAMES
                     if n in ranges and tuple(map(float, ranges[n])) != (1.0, 1.0)]
            if given:
                raise ParameterError(f"range(s) {', '.join(given)} perturb the plant, but model "
                                     "uncertainty is off (uncertainty=False)", "ranges")
        merged.update(ranges)
    out = []
    for name in RANGE_NAMES:
        try:
            lo, hi = (float(v) for v in merged[name])
        except (TypeError, ValueError):
            raise ParameterError(
                f"range {name} must be a pair (lo, hi), got {merged[name]!r}", "ranges") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ParameterError(f"range {name} must be finite with lo <= hi, got {(lo, hi)}",
                                 "ranges")
        if name.endswith("_start") and lo < 0:
            raise ParameterError(f"range {name} must be >= 0 s, got {(lo, hi)}", "ranges")
        if name in MODEL_RANGE_NAMES and lo <= 0:
            raise ParameterError(f"range {name} is a factor of the nominal value and must be "
                                 f"> 0, got {(lo, hi)}", "ranges")
        out.append((name, lo, hi))
    return tuple(out)


def check_ranges_cast(ranges: tuple, dtype) -> None:
    """Checked ``ranges`` whose bounds and widths (hi - lo, drawn as lo + (hi - lo) u) are
    finite in the compute ``dtype``; a one-line ParameterError naming the range."""
    f = np.dtype(dtype)
    with np.errstate(over="ignore", invalid="ignore"):
        for name, lo, hi in ranges:
            lo_c, hi_c = np.asarray(lo, f), np.asarray(hi, f)
            if not np.all(np.isfinite([lo_c, hi_c, hi_c - lo_c])):
                raise ParameterError(
                    f"{{ranges}} {name} ({lo:g}, {hi:g}) overflows {f.name} (largest "
                    f"{np.finfo(f).max:.3g}, for both ends and their difference); use a "
                    "smaller range" + (" or enable float64" if f == np.float32 else ""),
                    "ranges")


def ranges_dict(ranges: tuple) -> dict:
    """JSON form of checked ranges; factor ranges only when model uncertainty is on."""
    out = {name: [lo, hi] for name, lo, hi in ranges}
    if not has_uncertainty(ranges):
        for name in MODEL_RANGE_NAMES:
            out.pop(name, None)
    return out


def has_uncertainty(ranges: tuple) -> bool:
    """Whether checked ranges perturb the plant (some factor range is not (1, 1))."""
    return any((lo, hi) != (1.0, 1.0) for name, lo, hi in ranges if name in MODEL_RANGE_NAMES)


def _check_count(name):
    def check(value, resolved):
        return check_ensemble(value, name)

    return check


def _check_risk_name(risk, resolved) -> str:
    if risk not in RISKS:
        raise ParameterError(f"unknown {{risk}} {risk!r}; choose one of {', '.join(RISKS)}",
                             "risk")
    return risk


def _check_alpha(alpha, resolved) -> float:
    return check_risk("mean", alpha)[1]


def _check_ranges_setting(ranges, resolved) -> tuple:
    return check_ranges(ranges, resolved["uncertainty"])


def _ranges_json(ranges: tuple, values) -> dict:
    return ranges_dict(ranges)


def _risks():
    return list(RISKS)


@dataclasses.dataclass(frozen=True)
class Ensemble:
    """The settings of an ensemble objective (the robust objective's): K realisations per
    generation aggregated by a risk measure, and the fixed held-out ensemble of reports.

    Declared like :class:`ieho_jax.Task`'s settings (each field with its default and check;
    the keywords, JSON and command-line flags are derived from them); ``Ensemble(...)``
    checks its values. ``uncertainty`` is written to JSON only when on: a config without it
    (0.2.0 and older) has it off.
    """

    ensemble: int = setting(DEFAULT_ENSEMBLE, "robust: realisations per generation (K)",
                            check=_check_count("ensemble"), written="always",
                            flag=Flag(kind="int", metavar="K", group="objective"))
    risk: str = setting("mean", "robust: aggregate over the realisations (mean, worst, cvar)",
                        check=_check_risk_name, written="always",
                        flag=Flag(kind="str", choices=_risks, group="objective"))
    cvar_alpha: float = setting(DEFAULT_CVAR_ALPHA, "robust: worst fraction averaged by "
                                "risk=cvar", check=_check_alpha, written="always",
                                flag=Flag(kind="number", group="objective"))
    uncertainty: bool = setting(
        True, "robust: realisations perturb the plant too (m_c, I_c x U[0.8, 1.2], b x "
        "U[0.98, 1.02], the controller keeping its nominal g1, g2)",
        check=lambda v, r: check_uncertainty(v), written=lambda v, values: bool(v),
        missing=False,
        flag=Flag("--no-uncertainty", kind="off", group="objective",
                  help="robust: realisations perturb noise and disturbance only, not the "
                  "plant (by default m_c, I_c x U[0.8, 1.2] and b x U[0.98, 1.02], the "
                  "controller keeping its nominal g1, g2)"))
    ranges: tuple = setting(
        None, "robust: {name: (lo, hi)} of the disturbance draws (u_amp, w_amp, u_start, "
        "w_start) and, with uncertainty, the plant factors (m_c, I_c, b)",
        check=_check_ranges_setting, reset_with=("uncertainty",), written="always",
        to_json=_ranges_json, flag=None)
    heldout: int = setting(DEFAULT_HELDOUT, "robust: size of the fixed held-out report "
                           "ensemble", check=_check_count("heldout"), written="always",
                           flag=Flag(kind="int", metavar="N", group="objective"))

    def __post_init__(self):
        check_fields(self, _ensemble_default)
        _warn_unused_alpha(self)

    def replace(self, **given) -> "Ensemble":
        """New settings, checked again; ``ranges`` not given starts from the defaults when
        ``uncertainty`` changes (factor ranges exist only with model uncertainty). A
        ``cvar_alpha`` given with a risk other than cvar is kept but warns (it has no effect)."""
        unknown = sorted(set(given) - set(names_of(Ensemble)))
        if unknown:
            raise TypeError(f"unknown ensemble setting(s) {', '.join(unknown)}")
        new = build(Ensemble, resolve(Ensemble, self, given, _ensemble_default))
        if given.get("cvar_alpha") is not None:
            _warn_unused_alpha(new)
        return new

    def check_cast(self, dtype) -> None:
        """The traced numbers of the settings in the compute dtype, like the task's
        (:meth:`ieho_jax.Task.params`): every range and its width finite, and ``cvar_alpha``
        a normal number (``1e-300`` is 0 in float32: every fitness NaN); one line."""
        check_ranges_cast(self.ranges, dtype)
        f = np.dtype(dtype)
        if not self.cvar_alpha >= np.finfo(f).tiny:  # the reports show a CVaR whatever the risk
            raise ParameterError(f"{{cvar_alpha}}={self.cvar_alpha:g} is below the smallest "
                                 f"normal {f.name} ({np.finfo(f).tiny:.3g}); use a larger "
                                 "value (any alpha <= 1/ensemble already averages only the "
                                 "worst realisation)", "cvar_alpha")

    @property
    def has_uncertainty(self) -> bool:
        """Whether the realisations perturb the plant (some factor range is not (1, 1))."""
        return has_uncertainty(self.ranges)

    def to_config(self) -> dict:
        """The settings as JSON (the robust objective's config), in the format 0.2 wrote."""
        return to_config(self)

    @classmethod
    def from_config(cls, config: Mapping) -> "Ensemble":
        """Settings read back from :meth:`to_config` (a missing ``uncertainty`` is off)."""
        return cls(**config_options(cls, config, "ensemble"))


def _ensemble_default(field, resolved):
    return field.default


def _warn_unused_alpha(settings: Ensemble) -> None:
    """Warn when ``cvar_alpha`` is set away from its default while ``risk`` is not cvar (it
    is kept and written, as earlier versions did, so their files still read)."""
    if settings.risk != "cvar" and settings.cvar_alpha != DEFAULT_CVAR_ALPHA:
        warnings.warn(f"cvar_alpha={settings.cvar_alpha:g} has no effect with "
                      f"risk={settings.risk!r}: it applies to risk='cvar'", UserWarning,
                      stacklevel=3)


# ----------------------------------------------------------------------------------------
# Drawing realisations and aggregating (pure, traceable)


def heldout_key():
    """The fixed key of the held-out report ensemble (never a tuning key)."""
    return jax.random.fold_in(jax.random.key(HELDOUT_SEED), HELDOUT_TAG)


def draw_realisations(key, num: int, base: DisturbanceParams, ranges=None) -> Realisations:
    """K = ``num`` realisations from ``key``; pulse widths are those of ``base``.

    Realisation i uses ``k_i = split(key, num)[i]``; ``split(k_i)`` gives its noise key and the
    key of its four uniforms (u_amp, w_amp, u_start, w_start).
    """
    ranges = check_ranges(ranges) if not isinstance(ranges, tuple) else ranges
    dtype = jnp.asarray(base.u_amp).dtype
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    bounds = dict((name, (lo, hi)) for name, lo, hi in ranges)
    keys = jax.random.split(key, num)
    pair = jax.vmap(jax.random.split)(keys)  # (K, 2)
    noise_keys, draw_keys = pair[:, 0], pair[:, 1]

    def draw(keys, names):
        lo = jnp.asarray([bounds[n][0] for n in names], dtype)
        hi = jnp.asarray([bounds[n][1] for n in names], dtype)
        z = jax.vmap(lambda k: jax.random.uniform(k, (len(names),), dtype))(keys)  # (K, n)
        return lo[None, :] + (hi - lo)[None, :] * z

    v = draw(draw_keys, DISTURBANCE_RANGE_NAMES)
    factors = draw(jax.vmap(lambda k: jax.random.fold_in(k, MODEL_DRAW_TAG))(draw_keys),
                   MODEL_RANGE_NAMES)
    u_amp, w_amp, u_start, w_start = (v[:, i] for i in range(4))
    u_width = jnp.asarray(base.u_end, dtype) - jnp.asarray(base.u_start, dtype)
    w_width = jnp.asarray(base.w_end, dtype) - jnp.asarray(base.w_start, dtype)
    dist = DisturbanceParams(
        u_amp=u_amp, u_start=u_start, u_end=u_start + u_width,
        w_amp=w_amp, w_start=w_start, w_end=w_start + w_width,
    )
    return Realisations(noise_keys, dist, factors)


def realisation(real: Realisations, i: int) -> tuple:
    """(noise key, disturbance dict, mismatch dict) of realisation i, for
    :func:`ieho_jax.evaluate` (``key=``, ``disturbance=``, ``mismatch=``)."""
    dist = {name: float(np.asarray(v)[i]) for name, v in real.disturbance._asdict().items()}
    factors = np.asarray(real.factors)[i]
    mismatch = {name: float(f) for name, f in zip(MODEL_RANGE_NAMES, factors)}
    return real.noise_keys[i], dist, mismatch


def perturb(mismatch, factors):
    """The plant mismatch (a params-shaped NamedTuple of factors) times a realisation's
    (m_c, I_c, b) factors."""
    return mismatch._replace(**{name: getattr(mismatch, name) * factors[i]
                                for i, name in enumerate(MODEL_RANGE_NAMES)})


def aggregate(values, risk: str = "mean", cvar_alpha: float = DEFAULT_CVAR_ALPHA):
    """Aggregate costs over axis 0 (the realisations): mean, worst (max) or CVaR."""
    values = jnp.asarray(values)
    if risk == "mean":
        return jnp.mean(values, axis=0)
    if risk == "worst":
        return jnp.max(values, axis=0)
    if risk == "cvar":
        return cvar(values, cvar_alpha)
    raise ValueError(f"unknown risk {risk!r}; choose one of {', '.join(RISKS)}")


def cvar(values, alpha: float):
    """Mean of the worst alpha-fraction along axis 0 (the boundary sample weighted pro rata)."""
    values = jnp.asarray(values)
    k = values.shape[0]
    desc = -jnp.sort(-values, axis=0)
    start = jnp.arange(k, dtype=values.dtype) / k
    weights = jnp.clip(alpha - start, 0.0, 1.0 / k) / alpha  # sums to 1
    weights = weights.reshape((k,) + (1,) * (values.ndim - 1))
    return jnp.sum(weights * desc, axis=0)


#: Candidates per block of realisations on a CPU (:func:`realisations_per_block`): the
#: realisations of a P >= 512 population run one after another, a smaller population's in
#: blocks of about this many candidates (benchmarks/RESULTS.md, "Large batches").
CPU_BLOCK_CANDIDATES = 512


def realisations_per_block(num: int, population: int, backend: str = "xla",
                           gpu: bool | None = None) -> int:
    """How many of ``num`` realisations of a ``population`` run at once (one ``vmap``-ed
    block): all of them on a GPU or with the Pallas kernel (their grid takes the axis);
    on a CPU with the scan, ``max(1, CPU_BLOCK_CANDIDATES // P)`` (at most ``num``).

    On a CPU a (K, P) state of K x P candidates is K times the memory traffic of one
    rollout per step and leaves the caches (and ``vmap`` adds layout copies of the carry):
    K = 8 and 32 realisations of P = 400 vmapped cost 1.17 and 1.09 x K single rollouts of
    CPU time, run one after another (``lax.map``) 1.01 and 0.86 (benchmarks/RESULTS.md). A
    small population keeps a block of several realisations, so that the per-step overhead
    is shared."""
    gpu = on_gpu() if gpu is None else gpu
    if gpu or backend != "xla":
        return num
    return max(1, min(num, CPU_BLOCK_CANDIDATES // max(1, population)))


def ensemble_rollout(values, params: RolloutParams, model: Model, num_steps: int,
                     real: Realisations, record: bool = False, backend: str = "xla",
                     block: int | None = None):
    """Metrics of every (realisation, candidate): leaves (K, P); with ``chattering`` if record.

    Returns (Metrics, chattering (K, P) or None). backend: "xla" or "pallas" (metrics only:
    the kernel, ``vmap``-ed over the realisations, records no trajectory). block:
    realisations run at once (``vmap``), the blocks one after another (``lax.map``);
    None: :func:`realisations_per_block`. The block changes only float rounding (the same
    maths per realisation, fused differently: about 1 float32 ulp of the fitness).
    """

    def one(noise_key, dist, factors):
        p = params._replace(disturbance=dist, mismatch=perturb(params.mismatch, factors))
        if backend != "xla":
            if record:
                raise ValueError(f"backend={backend!r} records no trajectories")
            return rollout_metrics(values, p, model, num_steps, noise_key,
                                   backend=backend), None
        m, ys = rollout(values, p, model, num_steps, noise_key, record=record)
        if not record:
            return m, None
        tau = ys[:, 5:7, :]  # (N, 2, P)
        tv = jnp.sum(jnp.abs(tau[1:] - tau[:-1]), axis=(0, 1))
        return m, jnp.where(m.diverged, params.penalty, tv)

    xs = (real.noise_keys, real.disturbance, real.factors)
    num = real.factors.shape[0]
    if block is None:
        block = realisations_per_block(num, value_columns(values)[0].shape[0], backend)
    if block >= num:
        return jax.vmap(one)(*xs)
    return jax.lax.map(lambda x: one(*x), xs, batch_size=block if block > 1 else None)


def ensemble_fitness(key, values, params: RolloutParams, model: Model, num_steps: int, *,
                     num: int, ranges: tuple, risk: str, cvar_alpha: float,
                     backend: str = "xla", block: int | None = None):
    """Robust fitness (P,): the ``risk`` aggregate of f over ``num`` realisations from key
    (``block``: realisations at once, see :func:`ensemble_rollout`)."""
    real = draw_realisations(key, num, params.disturbance, ranges)
    m, _ = ensemble_rollout(values, params, model, num_steps, real, backend=backend,
                            block=block)
    return aggregate(m.fitness, risk, cvar_alpha)


# ----------------------------------------------------------------------------------------
# Batched evaluation on a (held-out) ensemble


@partial(jax.jit, static_argnames=("model", "num_steps", "num", "ranges"))
def ensemble_metrics(values, params, key, *, model, num_steps, num, ranges):
    """Per-(realisation, candidate) metrics and chattering over ``num`` realisations from key."""
    real = draw_realisations(key, num, params.disturbance, ranges)
    m, tv = ensemble_rollout(values, params, model, num_steps, real, record=True)
    out = {name: m[name] for name in METRIC_NAMES}
    out["diverged"] = m.diverged
    out["chattering"] = tv
    return out


def summarize(per_realisation: Mapping, cvar_alpha: float = DEFAULT_CVAR_ALPHA) -> dict:
    """{metric: {mean, worst, cvar}} over axis 0 of per-realisation metrics (floats or lists;
    None where a metric is unavailable, e.g. peak_error when T < 15 s)."""
    out = {}
    for name, v in per_realisation.items():
        if name == "diverged":
            out["diverged_fraction"] = np.mean(np.asarray(v, dtype=float), axis=0).tolist()
            continue
        v = np.asarray(v, dtype=float)
        out[name] = {
            "mean": _json_number(np.mean(v, axis=0)),
            "worst": _json_number(np.max(v, axis=0)),
            "cvar": _json_number(np.asarray(cvar(v, cvar_alpha))),
        }
    return out


def _json_number(a):
    """Floats (lists) with an unavailable value (NaN: peak_error when T < 15 s) as None."""
    a = np.asarray(a, float)
    if a.ndim == 0:
        return float(a) if np.isfinite(a) else None
    return [float(x) if np.isfinite(x) else None for x in a.tolist()]
