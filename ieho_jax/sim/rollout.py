"""The batched closed-loop rollout (docs/model.md#discretisation), composed from the model's values.

One control sample composes, in the order of docs/model.md#discretisation and
docs/model.md#sampled_data,

    reference (scenario) → kinematic law → controller law → torque limit → delay line, then m
    plant steps with the torque held: metrics → plant derivatives with the disturbance →
    Euler or RK4 update

(:func:`make_control`, then :func:`make_plant_step`; with the controller at the plant step,
m = 1, Euler and no delay, this is the one explicit-Euler step of the paper's loop)
from a static :class:`Model` (plant, controller, scenario, tuned parameter names) and traced
:class:`RolloutParams` (every number: new values never recompile). :func:`rollout` scans the
step over N time steps for a whole population at once; every function in the step is
elementwise over candidates (no ``vmap``-only construct), so the same step can run inside a
kernel.

Performance notes (see benchmarks/RESULTS.md). XLA:CPU turns every loop-carried array and
every fusion of a scan body into a separate kernel launch per time step, and it re-computes
shared transcendentals (cos ψ, sin ψ, tanh) inside every consumer fusion. The step therefore
(1) carries the state as three stacked arrays (plant, controller, accumulators) instead of
eighteen separate ones, (2) materialises the expensive shared intermediates once per step with
``lax.optimization_barrier`` (:func:`~ieho_jax.physics.fastmath.materialise`) and (3) computes
sin ψ and cos ψ from one range reduction. The maths is unchanged.

Nothing here validates input: :mod:`ieho_jax.sim.task` does, before anything compiles.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.physics.controllers import (
    Controller,
    ControllerContext,
    ControllerInput,
    wheel_torques,
)
from ieho_jax.physics.disturbance import pulses
from ieho_jax.physics.fastmath import compensated_add, materialise, sincos
from ieho_jax.physics.kinematic import KinematicParams, body_references, velocity_references
from ieho_jax.physics.robot import Plant
from ieho_jax.physics.scenarios import Scenario
from ieho_jax.util.checks import unavailable_as_none

if TYPE_CHECKING:  # the traced numbers are declared by the task's settings
    from ieho_jax.sim.task import RolloutParams

#: The names of the metrics of every evaluation, in order (docs/model.md#metrics).
METRIC_NAMES = (
    "ise_x",
    "ise_y",
    "iae_x",
    "iae_y",
    "fitness",
    "peak_error",
    "effort",
    "max_torque",
    "final_error",
)
PEAK_FROM_S = 15.0  # s; peak distance error is tracked from here on (docs/model.md#metrics)


@chex.dataclass(frozen=True)
class Metrics:
    """The metrics (docs/model.md#metrics), each shaped () for one candidate or (P,) for P.

    Behaves as a mapping too: ``m["fitness"]``, ``dict(m)``. Diverged rollouts carry the
    finite ``penalty`` in every float metric and ``diverged=True``.

    ``peak_error`` is unavailable (NaN here, ``None`` in :meth:`to_dict` and JSON) when the
    horizon ends before 15 s: no step has t >= 15 s to take the peak over.
    """

    ise_x: jax.Array  # m^2 s, ∫ x̃² dt
    ise_y: jax.Array  # m^2 s
    iae_x: jax.Array  # m s, ∫ |x̃| dt
    iae_y: jax.Array  # m s
    fitness: jax.Array  # ISE_x + ISE_y (eq. 28) + rho * effort
    peak_error: jax.Array  # m, max distance error for t >= 15 s
    effort: jax.Array  # N^2 m^2 s, ∫ (τR² + τL²) dt
    max_torque: jax.Array  # N m, max |τ|
    final_error: jax.Array  # m, distance error at T
    diverged: jax.Array  # bool, the state became non-finite

    def to_dict(self) -> dict[str, Any]:
        """Plain Python floats/bools (or lists for populations), for JSON; an unavailable
        metric (NaN: peak_error when T < 15 s) is None, so JSON holds null, never NaN."""
        return {name: unavailable_as_none(np.asarray(self[name]).tolist())
                for name in METRIC_NAMES + ("diverged",)}


@chex.dataclass(frozen=True)
class Trajectory:
    """Time series of one or more rollouts; each field (T_s,) or (T_s, P), T_s samples."""

    t: jax.Array  # s
    x: jax.Array  # m
    y: jax.Array  # m
    psi: jax.Array  # rad
    u: jax.Array  # m/s
    omega: jax.Array  # rad/s
    x_d: jax.Array  # m
    y_d: jax.Array  # m
    tau_r: jax.Array  # N m
    tau_l: jax.Array  # N m
    distance_error: jax.Array  # m
    metrics: Metrics


INTEGRATORS = ("euler", "rk4")  # the plant's integration methods (docs/model.md#sampled_data)


class Model(NamedTuple):
    """The static structure of a rollout (hashable: it selects a compiled program).

    ``substeps``, ``integrator`` and ``delay`` describe sampled-data control
    (docs/model.md#sampled_data): the controller runs every ``substeps`` plant steps (m =
    control_dt / dt), the plant is integrated by ``integrator`` ("euler" or "rk4") and a
    computed torque is applied ``delay`` control samples later. The defaults (1, "euler", 0)
    are the controller at the plant's step, explicit Euler, no delay.
    """

    plant: Plant
    controller: Controller
    scenario: Scenario
    tuned: tuple  # names of the columns of the decision values (controller gains, k_x, ...)
    substeps: int = 1  # plant steps per control sample, m = control_dt / dt
    integrator: str = "euler"  # "euler" or "rk4"
    delay: int = 0  # control samples between computing a torque and applying it

    @property
    def sampled(self) -> bool:
        """Whether the rollout is sampled-data (a controller slower than the plant step, RK4 or
        a delay) rather than the one-step loop of docs/model.md#discretisation."""
        return self.substeps != 1 or self.integrator != "euler" or self.delay != 0


def true_robot(p: "RolloutParams"):
    """The plant's true parameters: the nominal ones times the mismatch factors
    (docs/model.md#model_uncertainty). The controller keeps the nominal g1, g2 derived from
    ``p.robot``."""
    return type(p.robot)(*(v * f for v, f in zip(p.robot, p.mismatch)))


class PlantState(NamedTuple):
    """The plant's state (x, y, ψ, u, ω), each entry shaped (P,)."""

    x: jax.Array
    y: jax.Array
    psi: jax.Array
    u: jax.Array
    w: jax.Array


COMPENSATED_ACC = ("ise_x", "ise_y", "iae_x", "iae_y", "effort")  # integrals (Kahan sums)


class Accumulators(NamedTuple):
    """The running metrics of a rollout, each shaped (P,)."""

    # The integrals first (their rows are Kahan sums, COMPENSATED_ACC), then the maxima.
    ise_x: jax.Array
    ise_y: jax.Array
    iae_x: jax.Array
    iae_y: jax.Array
    effort: jax.Array
    peak_sq: jax.Array  # squared distance error: one sqrt at the end instead of every step
    max_tau: jax.Array


def value_columns(values) -> tuple:
    """The decision values as D columns shaped (P,): from a (P, D) array, or already a tuple
    of columns (the Pallas kernel loads each column separately)."""
    if isinstance(values, (tuple, list)):
        return tuple(values)
    return tuple(values[:, i] for i in range(values.shape[1]))


def split_values(values, model: Model, params: RolloutParams):
    """Decision values (P, D) -> (controller gains tuple, KinematicParams) for the step.

    Tuned names take their column of ``values`` (shaped (P,)); the others keep their scalar values
    from ``params`` (docs/model.md#tuned_parameters).
    """
    columns = dict(zip(model.tuned, value_columns(values)))
    gains = tuple(columns.get(g.name, params.gains[j])
                  for j, g in enumerate(model.controller.gains))
    kinematic = params.kinematic._replace(
        **{k: columns[k] for k in KinematicParams._fields if k in columns})
    return gains, kinematic


class Table(NamedTuple):
    """The per-step inputs of a rollout shared by every candidate
    (:func:`reference_table`).

    ``sample``: one row per control sample k (K = N / m rows): the reference x_d, y_d, x_d_dot,
    y_d_dot at t_k and, when noisy, the measurement noise n_u, n_ω drawn for that sample.
    ``plant``: one row per plant step n (N rows): the peak mask and the disturbance d_u, d_ω
    at t_n; with m > 1 also the reference positions x_d, y_d at t_n (the errors of the
    metrics between samples); with RK4 also the disturbance at t_n + dt/2 and t_n + dt.
    """

    sample: tuple
    plant: tuple


def reference_table(model: Model, num_steps: int, p: RolloutParams, noise_key,
                    noisy=True) -> Table:
    """Per-step inputs shared by every candidate: reference, disturbance, peak mask, noise.

    The measurement noise is one sequence per rollout, the same for every candidate of the
    population (common random numbers, docs/model.md#realistic_objective), drawn once per
    control sample (its power does not depend on the plant step, docs/model.md#sampled_data);
    sigma = 0 gives exact zeros.
    """
    m = model.substeps
    num_samples = num_steps // m
    t = jnp.arange(num_steps, dtype=p.dt.dtype) * p.dt
    x_d, y_d, x_d_dot, y_d_dot = model.scenario.reference(t)
    d_u, d_w = pulses(t, p.disturbance, p.dt)
    peak_mask = (t >= PEAK_FROM_S - 0.5 * p.dt).astype(t.dtype)
    # The controller samples the reference at the plant-grid times t_k = k m dt, so the errors
    # it computes are those of the metrics at the same step.
    sample = (x_d, y_d, x_d_dot, y_d_dot) if m == 1 else tuple(
        a[::m] for a in (x_d, y_d, x_d_dot, y_d_dot))
    plant = (peak_mask, d_u, d_w) + ((x_d, y_d) if m > 1 else ())
    if model.integrator == "rk4":
        # RK4's stages at t + dt/2 (on the half-step grid, whose window test uses dt/2) and
        # t + dt (docs/model.md#sampled_data)
        plant += pulses(t + 0.5 * p.dt, p.disturbance, 0.5 * p.dt)
        plant += pulses(t + p.dt, p.disturbance, p.dt)
    if not noisy:
        return Table(sample, plant)
    # Drawing 2N normals costs as much as a fifth of a P = 400 rollout on a CPU: skip it when
    # the noise is off (a traced test, so switching noise on does not recompile).
    z = jax.lax.cond(
        jnp.any(p.noise_sigma > 0),
        lambda k: jax.random.normal(k, (2, num_samples), t.dtype),
        lambda k: jnp.zeros((2, num_samples), t.dtype),
        noise_key,
    )
    n_u, n_w = z[0] * p.noise_sigma[0], z[1] * p.noise_sigma[1]
    return Table(sample + (n_u, n_w), plant)


# Float32 sums of N Euler increments round off about N u |sum| in the worst case (u = 2^-24);
# above 2^17 steps (bound 2^-7) the rollout keeps them as compensated (Kahan) sums, whose error
# 2 u |sum| + N u^2 sum|increments| stays near one ulp (see ieho_jax.sim.limits).
COMPENSATE_ABOVE = 2**17


def needs_compensation(num_steps: int, dtype) -> bool:
    """Whether a rollout of ``num_steps`` steps in ``dtype`` keeps compensated sums: when the
    worst-case round-off N u of plain sums exceeds 2^-7 (float32: N > 2^17; float64: never in
    practice, N > 2^46)."""
    u = float(np.finfo(np.dtype(dtype)).eps) / 2
    return num_steps * u > COMPENSATE_ABOVE * 2.0**-24


def initial_carry(values, model: Model, p: RolloutParams, ref0, compensated: bool = False):
    """(plant (5, P), controller (2 + S + 2 delay, P), accumulators (7, P)) at t = 0.

    compensated=True (see :func:`needs_compensation`): plant (10, P) and accumulators (12, P),
    whose last five rows hold the low-order parts of the Kahan sums
    (:func:`~ieho_jax.physics.fastmath.compensated_add`) of x, y, psi, u, omega and of ise_x,
    ise_y, iae_x, iae_y, effort. Each value and its compensation live in one array, so one
    fused kernel writes both."""
    num = value_columns(values)[0].shape[0]
    dtype = p.dt.dtype
    full = lambda v: jnp.full((num,), v, dtype)  # noqa: E731
    plant = PlantState(full(p.start[0]), full(p.start[1]), full(p.start[2]), full(0.0), full(0.0))
    # The backward differences of u_ref, ω_ref are 0 at the first step
    # (docs/model.md#stsm_controller): start the "previous" references at the first step's own
    # references.
    x_d, y_d, x_d_dot, y_d_dot = ref0
    _, kp = split_values(values, model, p)
    c, s = jnp.cos(plant.psi), jnp.sin(plant.psi)
    v_x, v_y = velocity_references(x_d - plant.x, y_d - plant.y, x_d_dot, y_d_dot, kp)
    u_ref0, w_ref0 = body_references(v_x, v_y, c, s, kp.a)
    ctrl_state = jax.tree.leaves(model.controller.init((num,), dtype))
    # The delay line: the torques (τR, τL) of the last `delay` samples, oldest first; zero
    # before the first computed torque arrives (docs/model.md#sampled_data).
    ctrl = [u_ref0, w_ref0, *ctrl_state, *(full(0.0) for _ in range(2 * model.delay))]
    acc = Accumulators(*(full(0.0) for _ in Accumulators._fields))
    zeros = [full(0.0) for _ in COMPENSATED_ACC] if compensated else []
    return jnp.stack([*plant, *zeros]), jnp.stack(ctrl), jnp.stack([*acc, *zeros])


def make_step(values, model: Model, p: RolloutParams, *, record: bool = False,
              smooth: bool = False, noisy: bool = True, compensated: bool = False):
    """One control sample (one step of docs/model.md#discretisation when the controller runs
    at the plant step; m plant steps of docs/model.md#sampled_data otherwise) for the
    population ``values``, as a ``lax.scan`` body.

    smooth=True asks the controller for its differentiable surrogate (for gradients; the STSM
    law replaces sign(S) by tanh(S / eps) and sqrt(|S|) by (S^2 + eps^2)^(1/4)).
    compensated=True keeps the plant state and the integral metrics as Kahan sums (the carry
    of :func:`initial_carry` with ``compensated=True``; for long float32 rollouts).
    Returns ``step(carry, xs) -> (carry, ys)``: the carry is :func:`initial_carry`'s three
    stacked arrays, xs one sample's rows of the :class:`Table` (the plant rows shaped (m,)
    when m > 1), ys (m, 8, P) or (8, P) when m = 1, or None. The maths is
    :func:`make_step_core`.
    """
    core = make_step_core(values, model, p, record=record, smooth=smooth, noisy=noisy,
                          compensated=compensated)
    m = model.substeps

    def step(carry, xs):
        sample_row, plant_rows = xs
        at = (lambda j: plant_rows) if m == 1 else (lambda j: tuple(a[j] for a in plant_rows))
        (plant, ctrl, acc), ys = core(unstack_carry(carry), sample_row, at)
        return (jnp.stack(plant), jnp.stack(ctrl), jnp.stack(acc)), ys

    return step


def unstack_carry(carry) -> tuple:
    """:func:`initial_carry`'s stacked arrays -> the state tuple :func:`make_step_core` steps."""
    return tuple(tuple(part) for part in carry)


def stack_state(state) -> tuple:
    """The inverse of :func:`unstack_carry` (for :func:`finalise`)."""
    return tuple(jnp.stack(part) for part in state)


def make_step_core(values, model: Model, p: RolloutParams, *, record: bool = False,
                   smooth: bool = False, noisy: bool = True, compensated: bool = False):
    """One control sample on the unstacked state, ``core(state, sample_row, plant_row) ->
    (state, ys)``: the controller once (:func:`make_control`), then the plant's m steps
    (:func:`make_plant_step`) with the applied torque held.

    state: (plant (x, y, ψ, u, ω), controller (u_ref, ω_ref at the previous sample, the
    controller's state leaves, the delay line), accumulators), each entry shaped (P,);
    sample_row: the sample's row of the :class:`Table` (scalars); plant_row(j): the row of
    its j-th plant step (j may be traced). Everything is elementwise over candidates, so the
    same core runs in :func:`rollout`'s scan and inside the Pallas kernel
    (:mod:`ieho_jax.sim.kernel`).
    """
    control = make_control(values, model, p, smooth=smooth, noisy=noisy)
    plant_step = make_plant_step(values, model, p, record=record, compensated=compensated)
    m = model.substeps

    def core(state, sample_row, plant_row):
        state, applied, shared = control(state, sample_row)
        # The first plant step of the sample shares the controller's cos ψ, sin ψ and errors
        # (the same state at the same time).
        state, ys = plant_step(state, applied, plant_row(0), shared)
        if m == 1:
            return state, ys
        rest = lambda s, j: plant_step(s, applied, plant_row(j))  # noqa: E731
        if not record:
            return jax.lax.fori_loop(1, m, lambda j, s: rest(s, j)[0], state), None
        state, more = jax.lax.scan(rest, state, jnp.arange(1, m))
        return state, jnp.concatenate([ys[None], more])

    return core


def make_control(values, model: Model, p: RolloutParams, *, smooth: bool = False,
                 noisy: bool = True):
    """The controller at one sample, ``control(state, sample_row) -> (state, (τR, τL) applied,
    shared)``, in the order of docs/model.md#discretisation: errors, kinematic law (eq. 9),
    the controller law on the measured (optionally noisy) velocities, eq. 11 inverted, the
    torque limit, then the delay line. ``shared`` is (cos ψ, sin ψ, x̃, ỹ, distance²) at the
    sample, for the plant step at the same time."""
    controller = model.controller
    gains, kp = split_values(values, model, p)
    dr = model.plant.derive(p.robot)  # nominal: what the controller knows
    # The controller's step is its sample period (p.control_dt equals p.dt when it runs at
    # the plant step). Scalar reciprocals once per rollout: XLA keeps x / c as a (slow)
    # vector division.
    ts = p.control_dt
    inv_ts = 1.0 / ts
    ctx = ControllerContext(dt=ts, g1=dr.g1, g2=dr.g2, inv_g1=1.0 / dr.g1, inv_g2=1.0 / dr.g2,
                            tau_max=p.tau_max, params=p.controller, smooth_eps=p.smooth_eps,
                            smooth=smooth)
    num = value_columns(values)[0].shape[0]
    state_tree = jax.tree.structure(controller.init((num,), p.dt.dtype))
    num_leaves = state_tree.num_leaves
    tau_max, delay = p.tau_max, model.delay

    def control(state, row):
        plant_rows, ctrl, acc_rows = state
        plant = PlantState(*plant_rows[:5])
        prev_u_ref, prev_w_ref = ctrl[0], ctrl[1]
        ctrl_state = jax.tree.unflatten(state_tree, list(ctrl[2:2 + num_leaves]))
        line = ctrl[2 + num_leaves:]
        if noisy:
            x_d, y_d, x_d_dot, y_d_dot, n_u, n_w = row  # 1. reference at t_k
            u_meas, w_meas = plant.u + n_u, plant.w + n_w
        else:
            x_d, y_d, x_d_dot, y_d_dot = row
            u_meas, w_meas = plant.u, plant.w
        # 2. errors (their integrals accumulate in the plant step)
        x_err = x_d - plant.x
        y_err = y_d - plant.y
        dist_sq = x_err * x_err + y_err * y_err
        # 3. kinematic law (eq. 9); cos ψ, sin ψ and tanh computed once for all consumers
        sin_psi, cos_psi = sincos(plant.psi)
        v_x, v_y = velocity_references(x_err, y_err, x_d_dot, y_d_dot, kp)
        c, s, v_x, v_y = materialise(cos_psi, sin_psi, v_x, v_y)
        u_ref, w_ref = body_references(v_x, v_y, c, s, kp.a)
        u_ref_dot = (u_ref - prev_u_ref) * inv_ts
        w_ref_dot = (w_ref - prev_w_ref) * inv_ts
        # 4. controller law on the measured velocities, eq. 11 inverted, optional saturation
        inp = ControllerInput(u_ref - u_meas, w_ref - w_meas, u_ref_dot, w_ref_dot)
        u1, u2, next_state = controller.law(gains, inp, ctrl_state, ctx)
        tau_r, tau_l = wheel_torques(u1, u2)
        tau_r = jnp.clip(tau_r, -tau_max, tau_max)
        tau_l = jnp.clip(tau_l, -tau_max, tau_max)
        next_leaves = jax.tree.leaves(next_state)
        tau_r, tau_l, u_ref, w_ref, *next_leaves = materialise(
            tau_r, tau_l, u_ref, w_ref, *next_leaves)
        # 5. the delay line: apply the torque computed `delay` samples ago (0 until then)
        if delay:
            applied, line = (line[0], line[1]), (*line[2:], tau_r, tau_l)
        else:
            applied = (tau_r, tau_l)
        new = (plant_rows, (u_ref, w_ref, *next_leaves, *line), acc_rows)
        return new, applied, (c, s, x_err, y_err, dist_sq)

    return control


def make_plant_step(values, model: Model, p: RolloutParams, *, record: bool = False,
                    compensated: bool = False):
    """One plant step with the applied torque held, ``plant_step(state, (τR, τL), plant_row,
    shared=None) -> (state, ys)``: the metrics at t from the true state and the applied
    torque, then the plant from t to t + dt by explicit Euler or RK4 with the disturbance at
    its stage times (docs/model.md#sampled_data). ``shared``: the controller's (cos ψ, sin ψ,
    x̃, ỹ, distance²) when it ran at this step (None: computed here from the row's reference).
    """
    plant_model = model.plant
    _, kp = split_values(values, model, p)
    dr_true = plant_model.derive(true_robot(p))  # the true plant (docs/model.md#model_uncertainty)
    dt = p.dt
    rk4 = model.integrator == "rk4"
    if rk4:
        half_dt, sixth_dt = 0.5 * dt, dt / 6.0

    def step(state, applied, row, shared=None):
        plant_rows, ctrl, acc_rows = state
        plant, acc = PlantState(*plant_rows[:5]), Accumulators(*acc_rows[:7])
        tau_r, tau_l = applied
        peak_mask, d_u, d_w = row[:3]
        if shared is None:
            x_d, y_d = row[3:5]
            x_err = x_d - plant.x
            y_err = y_d - plant.y
            dist_sq = x_err * x_err + y_err * y_err
            sin_psi, cos_psi = sincos(plant.psi)
            c, s = materialise(cos_psi, sin_psi)
        else:
            c, s, x_err, y_err, dist_sq = shared

        def derivatives(z, c, s, d_u, d_w):  # eqs. 8, 10 corrected, the disturbance at t
            return plant_model.derivatives(z, tau_r, tau_l, d_u, d_w, kp.a, c, s, dr_true)

        k1 = derivatives(plant, c, s, d_u, d_w)
        if rk4:
            k1 = materialise(*k1)
            d_u_mid, d_w_mid, d_u_end, d_w_end = row[-4:]

            def stage(z, k, h, d_u, d_w):
                # Each stage's state, cos and sin computed once for all their consumers (XLA
                # would otherwise recompute them inside every fusion that reads them).
                z = PlantState(*materialise(*(v + h * kv for v, kv in zip(z, k))))
                sin_z, cos_z = sincos(z.psi)
                cos_z, sin_z = materialise(cos_z, sin_z)
                return materialise(*derivatives(z, cos_z, sin_z, d_u, d_w))

            k2 = stage(plant, k1, half_dt, d_u_mid, d_w_mid)
            k3 = stage(plant, k2, half_dt, d_u_mid, d_w_mid)
            k4 = stage(plant, k3, dt, d_u_end, d_w_end)
            plant_inc = tuple((a + 2.0 * b + 2.0 * c_ + d) * sixth_dt
                              for a, b, c_, d in zip(k1, k2, k3, k4))
        else:
            plant_inc = tuple(v * dt for v in k1)  # Euler update
        # The integral metrics; with compensated=True the plant and the integrals as
        # compensated (Kahan) sums of their increments, so that float32 keeps increments far
        # below an ulp of the sum (small dt, long T). Row by row (elementwise), so the kernel
        # runs the same code.
        acc_inc = (x_err * x_err * dt, y_err * y_err * dt, jnp.abs(x_err) * dt,
                   jnp.abs(y_err) * dt, (tau_r * tau_r + tau_l * tau_l) * dt)
        peak_sq = jnp.maximum(acc.peak_sq, peak_mask * dist_sq)
        max_tau = jnp.maximum(acc.max_tau, jnp.maximum(jnp.abs(tau_r), jnp.abs(tau_l)))
        if compensated:
            new_plant, plant_comp = zip(*(compensated_add(v, c, d) for v, c, d in
                                          zip(plant_rows[:5], plant_rows[5:], plant_inc)))
            new_int, int_comp = zip(*(compensated_add(v, c, d) for v, c, d in
                                      zip(acc_rows[:5], acc_rows[7:], acc_inc)))
            out = ((*new_plant, *plant_comp), ctrl, (*new_int, peak_sq, max_tau, *int_comp))
        else:
            out = (tuple(v + d for v, d in zip(plant, plant_inc)), ctrl,
                   (*(v + d for v, d in zip(acc[:5], acc_inc)), peak_sq, max_tau))
        ys = None
        if record:
            ys = jnp.stack([plant.x, plant.y, plant.psi, plant.u, plant.w, tau_r, tau_l,
                            jnp.sqrt(dist_sq)])
        return out, ys

    return step


def finalise(carry, model: Model, num_steps: int, p: RolloutParams) -> Metrics:
    """Metrics from the final carry; diverged rollouts get the finite penalty.

    See docs/model.md#metrics.
    """
    plant, acc = PlantState(*carry[0][:5]), Accumulators(*carry[2][:7])
    t_end = num_steps * p.dt
    x_d, y_d, _, _ = model.scenario.reference(t_end)
    final_error = jnp.sqrt((x_d - plant.x) ** 2 + (y_d - plant.y) ** 2)
    values = {
        "ise_x": acc.ise_x,
        "ise_y": acc.ise_y,
        "iae_x": acc.iae_x,
        "iae_y": acc.iae_y,
        "fitness": acc.ise_x + acc.ise_y + p.rho * acc.effort,
        "peak_error": jnp.sqrt(acc.peak_sq),
        "effort": acc.effort,
        "max_torque": acc.max_tau,
        "final_error": final_error,
    }
    finite = jnp.all(jnp.isfinite(carry[0]), axis=0) & jnp.all(jnp.isfinite(carry[1]), axis=0)
    for v in values.values():
        finite &= jnp.isfinite(v)
    diverged = ~finite | (values["fitness"] >= p.penalty)
    clean = {k: jnp.where(diverged, p.penalty, v) for k, v in values.items()}
    # No step at t >= 15 s (T < 15 s): the peak error is unavailable, not 0
    has_peak = (num_steps - 1) * p.dt >= PEAK_FROM_S - 0.5 * p.dt
    clean["peak_error"] = jnp.where(has_peak, clean["peak_error"], jnp.nan)
    return Metrics(**clean, diverged=diverged)


def rollout(values, p: RolloutParams, model: Model, num_steps: int, noise_key=None,
            record: bool = False, smooth: bool = False, noisy: bool = True,
            compensated: bool | None = None, unroll: int = 1):
    """Pure rollout of a population.

    Args:
      values: (P, D) decision values, D = len(model.tuned).
      p: every number of the rollout (traced).
      model: the static structure (plant, controller, scenario, tuned names).
      num_steps: N, the number of time steps.
      noise_key: PRNG key of the measurement noise (used only where p.noise_sigma > 0).
      record: also return the time series.
      smooth: use the controller's differentiable surrogate (width p.smooth_eps), for jax.grad
        through the whole scan; the exact law otherwise.
      noisy: False compiles the rollout without the measurement-noise path (faster; the
        result equals a noisy rollout with p.noise_sigma = 0 exactly).
      compensated: keep Kahan sums of the state and integrals; None (default):
        :func:`needs_compensation` decides from N and the dtype (float32 above 2^17 steps).
      unroll: steps per iteration of the scan (``lax.scan(..., unroll=...)``; the same
        maths, measured on GPU by benchmarks/gpu.py).

    Returns:
      (Metrics, ys | None); ys (record=True): (N, 8, P) x, y, ψ, u, ω, τR, τL (the applied
      torques) and the distance error at the start of each plant step.
    """
    if noise_key is None:
        noise_key = jax.random.key(0)
    if compensated is None:
        compensated = needs_compensation(num_steps, p.dt.dtype)
    table = reference_table(model, num_steps, p, noise_key, noisy)
    carry = initial_carry(values, model, p, tuple(a[0] for a in table.sample[:4]), compensated)
    step = make_step(values, model, p, record=record, smooth=smooth, noisy=noisy,
                     compensated=compensated)
    m = model.substeps
    plant = table.plant if m == 1 else tuple(a.reshape(-1, m) for a in table.plant)
    carry, ys = jax.lax.scan(step, carry, (table.sample, plant), unroll=unroll)
    if record and m > 1:
        ys = ys.reshape((num_steps,) + ys.shape[2:])
    return finalise(carry, model, num_steps, p), ys
