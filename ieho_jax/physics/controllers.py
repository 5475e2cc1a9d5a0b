"""Dynamic controllers as values (docs/model.md#controllers), and a registry by name.

A :class:`Controller` replaces step 4 of docs/model.md#discretisation. It declares its gains (names
in tuning order, default bounds, units, a default value used when a gain is not tuned), its own
state (``init``) and constants (``default_params``, traced), and a pure law::

    law(gains, inp, state, ctx) -> (U1, U2, next_state)

``gains`` is a tuple of arrays in the declared order (each shaped like the population, or a scalar
when the gain is not tuned); ``inp`` a :class:`ControllerInput` (what docs/model.md#controllers says
a controller sees: e_v, e_ω, u̇_ref, ω̇_ref); ``state`` the controller's state from ``init``;
``ctx`` a :class:`ControllerContext` (dt, the nominal g1, g2, the torque limit, the controller's
constants, the smooth-surrogate switch). U1 = τR + τL and U2 = τR − τL in N·m; the rollout turns
them into wheel torques and applies the torque limit. ``next_state`` is the state after the Euler
update of docs/model.md#euler_update (integrals updated with this step's values).

Every function must be elementwise over candidates (no reductions across the population,
nothing that only works under ``vmap``), so the same law runs in a scan or inside a kernel.

Built-in (docs/model.md#controllers): ``stsm``, the super-twisting sliding-mode controller of
docs/model.md#stsm_controller (the paper's); ``smc``, first-order sliding mode with a boundary layer
(gains c, K, φ); ``pid``, a velocity-loop PID with feed-forward and conditional-integration
anti-windup (Kp, Ki, Kd). ``register_controller`` adds a user's controller, which is then available
by name everywhere (``evaluate``, ``tune``, ``compare``, ``sweep``, the CLI's ``--controller``).
"""

from __future__ import annotations

import functools
import inspect
import math
import numbers
from typing import Any, Callable, NamedTuple, Protocol

import jax
import jax.numpy as jnp

from ieho_jax.physics.fastmath import materialise
from ieho_jax.physics.kinematic import KinematicParams
from ieho_jax.util.registry import Registry


class Gain(NamedTuple):
    """One tunable gain of a controller: name, default bounds, unit and value when not tuned."""

    name: str
    lower: float
    upper: float
    unit: str = ""
    default: float | None = None  # used when the gain is not tuned (None: the box midpoint)
    description: str = ""
    domain: str = "real"  # values the law accepts: "real", "nonnegative" or "positive"
    # the search scale of the gain when tuned: "linear" (uniform in the box) or "log" (uniform
    # in log10 of the box; its default bounds must then be > 0). docs/model.md#search_scale
    scale: str = "linear"

    #: The fields added after the first version, with the default at which a gain's
    #: fingerprint (ieho_jax.util.fingerprint) is the one earlier versions computed.
    NEWER_FIELDS = {"scale": "linear"}

    def accepts(self, value: float) -> bool:
        """Whether the law is defined for this value (bounds and fixed values are checked)."""
        if self.domain == "positive":
            return value > 0
        if self.domain == "nonnegative":
            return value >= 0
        return True

    @property
    def value(self) -> float:
        return 0.5 * (self.lower + self.upper) if self.default is None else float(self.default)


class ControllerInput(NamedTuple):
    """What a controller sees at step n, each shaped like the population.

    See docs/model.md#controllers.
    """

    e_v: jax.Array  # m/s, u_ref − u (measured u)
    e_w: jax.Array  # rad/s, ω_ref − ω (measured ω)
    u_ref_dot: jax.Array  # m/s², backward difference of u_ref (0 at the first step)
    w_ref_dot: jax.Array  # rad/s², backward difference of ω_ref (0 at the first step)


class ControllerContext(NamedTuple):
    """Per-rollout constants a law may use (traced numbers, except ``smooth``)."""

    dt: jax.Array  # s
    g1: jax.Array  # nominal input gain of the u channel, 1 / (b M11)
    g2: jax.Array  # nominal input gain of the ω channel, (d/2) / (b M22)
    inv_g1: jax.Array  # 1 / g1
    inv_g2: jax.Array  # 1 / g2
    tau_max: jax.Array  # N m, wheel-torque limit (+inf: none)
    params: Any  # the controller's own constants (its ``default_params`` type)
    smooth_eps: jax.Array  # width of the smooth surrogate (gradient tuning)
    smooth: bool  # static: use the differentiable surrogate of a non-smooth law


class ControlLaw(Protocol):
    """``law(gains, inp, state, ctx) -> (U1, U2, next_state)``: U1 = τR + τL and U2 = τR − τL
    in N·m shaped like the population, ``next_state`` of the structure ``init`` builds."""

    def __call__(self, gains: tuple, inp: ControllerInput, state: Any,
                 ctx: ControllerContext) -> tuple[jax.Array, jax.Array, Any]: ...


class StateInit(Protocol):
    """``init(shape, dtype) -> state``: the controller's state, a pytree of arrays of that
    shape (the population's), all 0 at t = 0."""

    def __call__(self, shape: tuple, dtype: Any) -> Any: ...


class Controller(NamedTuple):
    """A dynamic controller as a value (see the module docstring)."""

    name: str
    gains: tuple  # (Gain, ...) in tuning order
    init: Callable  # StateInit: (shape, dtype) -> state (arrays of that shape, all 0)
    law: Callable  # ControlLaw: (gains, inp, state, ctx) -> (U1, U2, next_state)
    default_params: Any = ()  # NamedTuple of traced constants (e.g. STSM's k2 sign)
    description: str = ""
    smooth: bool = True  # the law has a differentiable form when ctx.smooth is True

    @property
    def gain_names(self) -> tuple:
        return tuple(g.name for g in self.gains)


def zeros_init(state_type) -> Callable:
    """An ``init`` for a NamedTuple state whose fields all start at 0.

    See docs/model.md#controllers.
    """

    def init(shape, dtype):
        return state_type(*(jnp.zeros(shape, dtype) for _ in state_type._fields))

    return init


# ---------------------------------------------------------------------------------------- STSM
# (docs/model.md#stsm_controller, eqs. 12-22)


class STSMState(NamedTuple):
    """Integral states of the STSM law; each has the shape of the population."""

    int_e_v: jnp.ndarray  # ∫ e_v dt, m
    int_e_w: jnp.ndarray  # ∫ e_ω dt, rad
    int_sign_s1: jnp.ndarray  # ∫ sign(S1) dt, s
    int_sign_s2: jnp.ndarray  # ∫ sign(S2) dt, s


class STSMParams(NamedTuple):
    k2_sign: float = 1.0  # +1: eq. 22 as derived; -1: as printed (docs/model.md#stsm_controller)


def super_twist(surface):
    """The super-twisting term √|S| sign(S) of eq. 15."""
    return jnp.sqrt(jnp.abs(surface)) * jnp.sign(surface)


def _sign_and_twist(ctx: ControllerContext):
    """sign(S) and √|S| sign(S), or their smooth surrogates tanh(S/ε) and (S² + ε²)^¼ tanh(S/ε)."""
    if not ctx.smooth:
        return jnp.sign, super_twist
    eps = ctx.smooth_eps
    eps2 = eps * eps

    def sign(s):
        return jnp.tanh(s / eps)

    def twist(s):
        return jnp.sqrt(jnp.sqrt(s * s + eps2)) * sign(s)

    return sign, twist


def stsm_law(gains, inp: ControllerInput, state: STSMState, ctx: ControllerContext):
    """Eqs. 12 and 22 (+k2 as derived; ``k2_sign = -1`` for the printed sign).

    See docs/model.md#stsm_controller.
    """
    k1, lam, k2 = gains
    k2 = k2 * ctx.params.k2_sign
    sign, twist = _sign_and_twist(ctx)
    s1 = inp.e_v + k1 * state.int_e_v  # eq. 12
    s2 = inp.e_w + k1 * state.int_e_w
    u1 = (inp.u_ref_dot + k1 * inp.e_v + lam * twist(s1) + k2 * state.int_sign_s1) * ctx.inv_g1
    u2 = (inp.w_ref_dot + k1 * inp.e_w + lam * twist(s2) + k2 * state.int_sign_s2) * ctx.inv_g2
    u1, u2, s1, s2 = materialise(u1, u2, s1, s2)  # each computed once (see fastmath)
    dt = ctx.dt
    next_state = STSMState(  # docs/model.md#euler_update: ∫e += e dt, ∫sign(S) += sign(S) dt
        state.int_e_v + inp.e_v * dt,
        state.int_e_w + inp.e_w * dt,
        state.int_sign_s1 + sign(s1) * dt,
        state.int_sign_s2 + sign(s2) * dt,
    )
    return u1, u2, next_state


#: The paper's super-twisting sliding-mode controller, gains (k1, lam, k2)
#: (docs/model.md#stsm_controller).
STSM = Controller(
    name="stsm",
    gains=(
        Gain("k1", 0.01, 30.0, "1/s", 23.740, "sliding-surface and proportional gain",
             "nonnegative"),
        Gain("lam", 0.01, 30.0, "(m/s)^1/2 / s", 16.843, "super-twisting gain λ",
             "nonnegative"),
        Gain("k2", 0.0, 1.0, "m/s^2", 4.889e-4, "integral-of-sign gain", "nonnegative"),
    ),
    init=zeros_init(STSMState),
    law=stsm_law,
    default_params=STSMParams(),
    description="super-twisting sliding-mode controller, the paper's "
    "(docs/model.md#stsm_controller)",
)


def wheel_torques(u1, u2):
    """Eq. 11 inverted: (τR, τL) from U1 = τR + τL and U2 = τR − τL."""
    return 0.5 * (u1 + u2), 0.5 * (u1 - u2)


# ---------------------------------------------------------------------------------------- SMC:
# first-order sliding mode with a boundary layer (docs/model.md#smc_controller)


class SMCState(NamedTuple):
    """Integral states of the SMC law; each has the shape of the population."""

    int_e_v: jnp.ndarray  # ∫ e_v dt, m
    int_e_w: jnp.ndarray  # ∫ e_ω dt, rad


def saturation(z):
    """sat(z) = min(1, max(−1, z)), the boundary-layer switching function."""
    return jnp.clip(z, -1.0, 1.0)


def smc_law(gains, inp: ControllerInput, state: SMCState, ctx: ControllerContext):
    """S = e + c∫e dt; U = (ref_dot + c e + K sat(S/φ)) / g (docs/model.md#smc_controller).

    With u̇ ≈ g1 U1 this makes Ṡ = −K sat(S/φ): sign(S) outside the layer |S| ≤ φ, a linear
    law of slope K/φ inside it (φ → 0 gives the discontinuous sign(S)). ``sat`` is continuous,
    so the same law serves the smooth (gradient) rollouts.
    """
    c, k, phi = gains
    inv_phi = 1.0 / phi
    s1 = inp.e_v + c * state.int_e_v
    s2 = inp.e_w + c * state.int_e_w
    u1 = (inp.u_ref_dot + c * inp.e_v + k * saturation(s1 * inv_phi)) * ctx.inv_g1
    u2 = (inp.w_ref_dot + c * inp.e_w + k * saturation(s2 * inv_phi)) * ctx.inv_g2
    dt = ctx.dt
    next_state = SMCState(state.int_e_v + inp.e_v * dt, state.int_e_w + inp.e_w * dt)
    return u1, u2, next_state


#: First-order sliding mode with a boundary layer, gains (c, K, phi)
#: (docs/model.md#smc_controller).
SMC = Controller(
    name="smc",
    gains=(
        Gain("c", 0.01, 30.0, "1/s", 5.0, "sliding-surface gain", "nonnegative"),
        Gain("K", 0.01, 30.0, "m/s^2", 5.0, "switching gain", "nonnegative"),
        Gain("phi", 0.001, 1.0, "m/s", 0.05, "boundary-layer width φ", "positive"),
    ),
    init=zeros_init(SMCState),
    law=smc_law,
    description="first-order sliding mode with a boundary layer sat(S/φ) "
    "(docs/model.md#smc_controller)",
)


# ---------------------------------------------------------------------------------------- PID:
# velocity-loop PID with feed-forward and conditional-integration anti-windup
# (docs/model.md#pid_controller)


class PIDState(NamedTuple):
    """PID states; each has the shape of the population."""

    int_e_v: jnp.ndarray  # ∫ e_v dt, m (frozen at steps where a wheel saturates)
    int_e_w: jnp.ndarray  # ∫ e_ω dt, rad
    prev_e_v: jnp.ndarray  # e_v at the previous step, m/s
    prev_e_w: jnp.ndarray  # e_ω at the previous step, rad/s
    started: jnp.ndarray  # 0 at the first step, 1 after it (ė = 0 at the first step)
    d_v: jnp.ndarray  # filtered ė_v of the previous step, m/s² (Tf > 0; else 0)
    d_w: jnp.ndarray  # filtered ė_ω of the previous step, rad/s² (Tf > 0; else 0)


class PIDParams(NamedTuple):
    """The PID's constants (docs/model.md#pid_controller)."""

    Tf: float = 0.0  # s, time constant of the derivative's first-order filter (0: unfiltered)
    #: Constants a task's config writes only when they differ from these defaults (configs
    #: and run ids of PID tasks stay those earlier versions wrote).
    written_when_set = ("Tf",)


def pid_law(gains, inp: ControllerInput, state: PIDState, ctx: ControllerContext):
    """U = (ref_dot + Kp e + Ki ∫e dt + Kd ė) / g, ė the backward difference, or with
    ``Tf > 0`` that difference through a first-order filter (docs/model.md#pid_controller):
    d[n] = d[n-1] + Ts / (Tf + Ts) (ė_raw[n] − d[n-1]), d = 0 at the first step, Ts = dt.

    Anti-windup (conditional integration): when a torque limit is set and either wheel's
    torque (τR, τL) = ((U1 + U2)/2, (U1 − U2)/2) exceeds it at this step, neither integral is
    updated at this step. Without a limit (tau_max = +inf) the integrals always update.
    """
    kp, ki, kd = gains
    inv_dt = 1.0 / ctx.dt
    raw_v = state.started * (inp.e_v - state.prev_e_v) * inv_dt
    raw_w = state.started * (inp.e_w - state.prev_e_w) * inv_dt
    tf = ctx.params.Tf
    filtered = tf > 0  # Tf = 0 selects the raw difference: the unfiltered law, bit for bit
    alpha = ctx.dt / (tf + ctx.dt)
    d_v = jnp.where(filtered, state.d_v + alpha * (raw_v - state.d_v), 0.0)
    d_w = jnp.where(filtered, state.d_w + alpha * (raw_w - state.d_w), 0.0)
    de_v = jnp.where(filtered, d_v, raw_v)
    de_w = jnp.where(filtered, d_w, raw_w)
    u1 = (inp.u_ref_dot + kp * inp.e_v + ki * state.int_e_v + kd * de_v) * ctx.inv_g1
    u2 = (inp.w_ref_dot + kp * inp.e_w + ki * state.int_e_w + kd * de_w) * ctx.inv_g2
    tau_r, tau_l = wheel_torques(u1, u2)
    saturated = jnp.maximum(jnp.abs(tau_r), jnp.abs(tau_l)) > ctx.tau_max
    integrate = jnp.where(saturated, 0.0, ctx.dt)
    next_state = PIDState(
        state.int_e_v + inp.e_v * integrate,
        state.int_e_w + inp.e_w * integrate,
        inp.e_v,
        inp.e_w,
        jnp.ones_like(state.started),
        d_v,
        d_w,
    )
    return u1, u2, next_state


#: The velocity-loop PID with feed-forward and conditional-integration anti-windup, gains
#: (Kp, Ki, Kd) (docs/model.md#pid_controller).
PID = Controller(
    name="pid",
    gains=(
        Gain("Kp", 0.01, 100.0, "1/s", 20.0, "proportional gain", "nonnegative"),
        Gain("Ki", 0.0, 500.0, "1/s^2", 50.0, "integral gain", "nonnegative"),
        Gain("Kd", 0.0, 1.0, "-", 0.0, "derivative gain", "nonnegative"),
    ),
    init=zeros_init(PIDState),
    law=pid_law,
    default_params=PIDParams(),
    description="velocity-loop PID with feed-forward and conditional-integration anti-windup "
    "(docs/model.md#pid_controller)",
)


# ----------------------------------------------------------------------------------------
# Registry


GAIN_DOMAINS = ("real", "nonnegative", "positive")
GAIN_SCALES = ("linear", "log")  # the search scales of a tuned gain (Gain.scale)
#: Names a gain may not take: the kinematic law's constants (docs/model.md#tuned_parameters).
#: Tuned names share one namespace (``tuned=("k1", "k_x")``), so a gain called ``a`` would
#: also set the kinematic law's ``a`` (docs/model.md#kinematic_law).
RESERVED_GAIN_NAMES = KinematicParams._fields


def _real(value) -> float | None:
    """``value`` as a float when it is a real number (not a bool, not a string), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, numbers.Real):
        return float(value)
    dtype, shape = getattr(value, "dtype", None), getattr(value, "shape", None)
    if shape == () and dtype is not None and (jnp.issubdtype(dtype, jnp.floating)
                                              or jnp.issubdtype(dtype, jnp.integer)):
        return float(value)
    return None


def check_constants(owner: str, params) -> None:
    """A controller's constants (``default_params`` or a task's ``controller_params``): real
    finite numbers, stsm's ``k2_sign`` ±1 (the sign of eq. 22) and pid's ``Tf`` >= 0."""
    if isinstance(params, STSMParams) and _real(params.k2_sign) not in (1.0, -1.0):
        raise ValueError(f"{owner}: k2_sign must be +1 (eq. 22 as derived) or -1 (as printed), "
                         f"got {params.k2_sign!r}")
    if isinstance(params, PIDParams):
        tf = _real(params.Tf)
        if tf is None or not (math.isfinite(tf) and tf >= 0):
            raise ValueError(f"{owner}: Tf must be a finite time constant >= 0 s (0: the "
                             f"unfiltered derivative), got {params.Tf!r}")


def _check_gain(name: str, g) -> None:
    if not isinstance(g, Gain):
        raise TypeError(f"controller {name!r}: gains must be Gain values "
                        f"(ieho_jax.Gain(name, lower, upper, ...)), got {g!r}")
    if not isinstance(g.name, str) or not g.name.isidentifier():
        raise ValueError(f"controller {name!r}: a gain name must be an identifier (letters, "
                         f"digits and _, not starting with a digit), got {g.name!r}")
    if g.name in RESERVED_GAIN_NAMES:
        raise ValueError(f"controller {name!r}: gain name {g.name!r} is reserved for the "
                         f"kinematic law's constants ({', '.join(RESERVED_GAIN_NAMES)}); "
                         "rename the gain")
    lo, hi = _real(g.lower), _real(g.upper)
    default = None if g.default is None else _real(g.default)
    if lo is None or hi is None or (g.default is not None and default is None):
        raise TypeError(f"controller {name!r}: gain {g.name} needs real numbers for its bounds "
                        f"and default, got ({g.lower!r}, {g.upper!r}), default {g.default!r}")
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"controller {name!r}: gain {g.name} needs finite "
                         f"bounds lower < upper, got ({g.lower}, {g.upper})")
    if default is not None and not math.isfinite(default):
        raise ValueError(f"controller {name!r}: gain {g.name} needs a finite default (or "
                         f"None: the box midpoint), got {g.default!r}")
    if g.domain not in GAIN_DOMAINS:
        raise ValueError(f"controller {name!r}: gain {g.name} has domain "
                         f"{g.domain!r}; choose one of {', '.join(GAIN_DOMAINS)}")
    if not (g.accepts(lo) and g.accepts(g.value)):
        raise ValueError(f"controller {name!r}: gain {g.name} must be "
                         f"{g.domain}, but its default bounds or value are not")
    if g.scale not in GAIN_SCALES:
        raise ValueError(f"controller {name!r}: gain {g.name} has scale {g.scale!r}; choose "
                         f"one of {', '.join(GAIN_SCALES)}")
    if g.scale == "log" and not lo > 0:
        raise ValueError(f"controller {name!r}: gain {g.name} has scale 'log', which needs "
                         f"default bounds > 0, got ({g.lower}, {g.upper})")


def check_controller(controller: Controller) -> Controller:
    """Validate a Controller's gains, constants and law (the registry checks its type and
    name); a one-line error for each problem, before anything compiles."""
    name = controller.name
    if not isinstance(controller.gains, (tuple, list)):
        raise TypeError(f"controller {name!r}: gains must be a tuple of Gain values, got "
                        f"{type(controller.gains).__name__}")
    if not controller.gains:
        raise ValueError(f"controller {name!r} declares no gains")
    for g in controller.gains:
        _check_gain(name, g)
    names = [g.name for g in controller.gains]
    if len(set(names)) != len(names):
        raise ValueError(f"controller {name!r} repeats a gain name: {names}")
    params = controller.default_params
    if not (isinstance(params, tuple) and (hasattr(params, "_fields") or params == ())):
        raise TypeError(f"controller {name!r}: default_params must be a NamedTuple of numbers "
                        f"(e.g. STSMParams(k2_sign=1.0)) or (), got {type(params).__name__}")
    for field, value in zip(getattr(params, "_fields", ()), params):
        v = _real(value)
        if v is None or not math.isfinite(v):
            raise ValueError(f"controller {name!r}: constant {field} must be a finite real "
                             f"number, got {value!r}")
    check_constants(f"controller {name!r}", params)
    if not isinstance(controller.smooth, bool):
        raise TypeError(f"controller {name!r}: smooth must be True or False, got "
                        f"{controller.smooth!r}")
    if not isinstance(controller.description, str):
        raise TypeError(f"controller {name!r}: description must be a string, got "
                        f"{controller.description!r}")
    if not callable(controller.law) or not callable(controller.init):
        raise TypeError(f"controller {name!r}: law and init must be callables")
    try:
        _check_law(controller)
    except TypeError as exc:
        if "unhashable" not in str(exc):
            raise
        _check_law.__wrapped__(controller)  # a value that cannot be a cache key: check anyway
    return controller


def _signature_error(fn, name: str, what: str, expected: str, *args) -> None:
    try:
        inspect.signature(fn).bind(*args)
    except TypeError:
        raise TypeError(f"controller {name!r}: {what} must take {expected}, got "
                        f"{what}{inspect.signature(fn)}") from None
    except ValueError:  # pragma: no cover - builtins without a signature
        pass


def _floating(leaf) -> bool:
    return jnp.issubdtype(leaf.dtype, jnp.floating)


def _returned(x) -> str:
    """What a user function returned, for a one-line message: shape and dtype, or the type."""
    if hasattr(x, "shape") and hasattr(x, "dtype"):
        return f"shape {tuple(x.shape)} {x.dtype}"
    return type(x).__name__


@functools.lru_cache(maxsize=256)
def _check_law(controller: Controller) -> None:
    """The law's and init's signatures (:class:`ControlLaw`, :class:`StateInit`) and what
    they return (shapes and real floating dtypes), traced abstractly for two candidates
    (``jax.eval_shape``: nothing compiles), once per controller value; with ``smooth`` the
    law's smooth form too."""
    name = controller.name
    _signature_error(controller.init, name, "init", "(shape, dtype)", 0, 0)
    _signature_error(controller.law, name, "law", "(gains, inp, state, ctx)", 0, 0, 0, 0)
    shape, dtype = (2,), jnp.float32
    try:
        state = jax.eval_shape(lambda: controller.init(shape, dtype))
    except Exception as exc:  # noqa: BLE001 - any failure of the user's init while tracing
        raise TypeError(f"controller {name!r}: init(shape, dtype) fails on shape {shape}: "
                        f"{type(exc).__name__}: {' '.join(str(exc).split())[:160]}") from None
    for leaf in jax.tree.leaves(state):
        if leaf.shape != shape or not _floating(leaf):
            raise ValueError(f"controller {name!r}: init(shape, dtype) must build floating "
                             f"arrays of that shape (the population's), got {_returned(leaf)} "
                             f"for init({shape}, float32)")
    column = jax.ShapeDtypeStruct(shape, dtype)
    scalar = jax.ShapeDtypeStruct((), dtype)
    inp = ControllerInput(column, column, column, column)
    numbers = (scalar,) * 7  # dt, g1, g2, 1/g1, 1/g2, tau_max, smooth_eps
    params = jax.tree.map(lambda v: scalar, controller.default_params)
    gains = tuple(column for _ in controller.gains)
    for smooth in (False, True) if controller.smooth else (False,):
        _check_law_output(controller, smooth, gains, inp, state, numbers, params)


def _check_law_output(controller, smooth, gains, inp, state, numbers, params) -> None:
    name, shape = controller.name, inp.e_v.shape
    where = " with ctx.smooth=True (pass smooth=False if it has no smooth form)" if smooth else ""

    def law(g, i, s, n, p):
        ctx = ControllerContext(*n[:6], params=p, smooth_eps=n[6], smooth=smooth)
        return controller.law(g, i, s, ctx)

    try:
        out = jax.eval_shape(law, gains, inp, state, numbers, params)
    except Exception as exc:  # noqa: BLE001 - any failure of the user's law while tracing
        raise TypeError(f"controller {name!r}: its law fails on {len(gains)} gains shaped like "
                        f"the population{where}: {type(exc).__name__}: "
                        f"{' '.join(str(exc).split())[:160]}") from None
    if not (isinstance(out, tuple) and len(out) == 3):
        raise TypeError(f"controller {name!r}: law must return (U1, U2, next_state), got "
                        f"{type(out).__name__}{f' of {len(out)}' if isinstance(out, tuple) else ''}"
                        f"{where}")
    u1, u2, next_state = out
    for label, u in (("U1", u1), ("U2", u2)):
        if getattr(u, "shape", None) != shape or not _floating(u):
            raise ValueError(f"controller {name!r}: law must return {label} as floating arrays "
                             f"shaped like the population {shape}, got {_returned(u)}{where}")
    if jax.tree.structure(next_state) != jax.tree.structure(state) or any(
            a.shape != b.shape or not _floating(a) for a, b in zip(
                jax.tree.leaves(next_state), jax.tree.leaves(state))):
        raise ValueError(f"controller {name!r}: law must return a next_state of the structure, "
                         f"shapes and floating dtypes init builds{where}")


#: The controllers by name (``stsm``, ``smc``, ``pid`` and any registered with
#: :func:`register_controller`); see docs/model.md#controllers.
CONTROLLERS: Registry[Controller] = Registry("controller", Controller, check_controller,
                                             [STSM, SMC, PID])
register_controller = CONTROLLERS.register
get_controller = CONTROLLERS.resolve
