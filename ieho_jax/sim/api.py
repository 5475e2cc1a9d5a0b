"""Public entry points of the simulation: :func:`evaluate`, :func:`simulate`, ensembles.

Each builds (or takes) a :class:`~ieho_jax.sim.task.Task` with :func:`make_task`, checks the
decision values against it, and runs the compiled rollout; everything is validated before
anything compiles.
"""

from __future__ import annotations

from functools import partial
from typing import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.sharding import (
    gather,
    pad_population,
    per_device,
    population_mesh,
    population_sharding,
    put,
)
from ieho_jax.sim import ensemble as _ens
from ieho_jax.sim.kernel import DEFAULT_BACKEND, pallas_rollout, resolve_backend
from ieho_jax.sim.limits import guard_rollout
from ieho_jax.sim.rollout import Metrics, Trajectory, rollout
from ieho_jax.sim.task import check_values, make_task
from ieho_jax.util.checks import float_dtype, resolve_key


@partial(jax.jit, static_argnames=("model", "num_steps", "noisy", "backend", "mesh"))
def evaluate_jit(values, p, noise_key, *, model, num_steps, noisy=True, backend="xla",
                 mesh=None):
    """The compiled metrics-only rollout (one program per model, P, N, noise path and
    backend). backend "pallas" with a multi-device ``mesh`` runs the kernel on each device's
    slice of the population (``shard_map``)."""
    if backend != "pallas":
        return rollout(values, p, model, num_steps, noise_key, noisy=noisy)[0]

    def kernel(v, prm, k):
        return pallas_rollout(v, prm, model, num_steps, k, noisy=noisy)

    if mesh is None:
        return kernel(values, p, noise_key)
    return per_device(kernel, mesh, 0, 3)(values, p, noise_key)


@partial(jax.jit, static_argnames=("model", "num_steps", "every", "noisy"))
def _simulate_jit(values, p, noise_key, *, model, num_steps, every, noisy=True):
    metrics, ys = rollout(values, p, model, num_steps, noise_key, record=True, noisy=noisy)
    ys = ys[::every]
    t = jnp.arange(num_steps, dtype=p.dt.dtype)[::every] * p.dt
    x_d, y_d, _, _ = model.scenario.reference(t)
    return metrics, ys, t, x_d, y_d


def _values(values, options: dict):
    """The decision values: the first argument, or the 0.1 keyword ``gains=`` given an array
    (``gains`` as a dict is the task option: the values of untuned controller gains)."""
    if values is None:
        given = options.get("gains")
        if given is None or isinstance(given, Mapping):
            raise TypeError("missing the decision values: pass them first, shaped (D,) or (P, D)")
        values = options.pop("gains")
    return values


def evaluate(values=None, scenario=None, dt=None, *, task=None, key=None, devices=None,
             backend: str = DEFAULT_BACKEND, **options) -> Metrics:
    """Closed-loop metrics of a batch of parameter vectors (docs/model.md#metrics).

    Args:
      values: (D,) or (P, D) decision values in the task's ``tuned`` order — for the default
        STSM task the gains (k1, λ, k2); ``tuned=("Kp", "Ki", "Kd", "k_x")`` with
        ``controller="pid"`` takes those four columns.
      scenario: "fixed_point", "scenario1" (circle, default), "scenario2" (figure-eight), a
        registered name or a Scenario.
      dt: Euler step, s (5e-3 for tuning, 1e-3 for reported tables).
      task: a Task (or task config dict) to evaluate; the other arguments override it.
      key: PRNG key (or int seed) of the measurement noise; required when noise is on. Same
        key, same noise (one sequence shared by the whole population,
        docs/model.md#realistic_objective).
      devices: where the population runs: None (all local devices, the population split over
        them; under ``jax.distributed`` the devices of every process), an int n (the first
        n) or a list of devices.
      backend: "xla" (the ``lax.scan`` over time steps), "pallas" (the whole time loop in one
        Pallas kernel, :mod:`ieho_jax.sim.kernel`; off a GPU it runs in interpret mode: slow,
        for checking) or "auto" (default: pallas on a GPU, xla elsewhere). Both give the same
        metrics to float32 rounding.
      **options: any :func:`~ieho_jax.sim.task.make_task` option: ``controller`` (name or
        Controller), ``tuned``, ``T`` (63 s), ``robot``, ``kinematic``, ``disturbance``,
        ``tau_max``, ``literal_k2_sign``, ``start``, ``penalty``, ``noise`` (σ_u m/s, σ_ω
        rad/s), ``rho`` (effort weight), ``objective``, ``mismatch``, ``gains`` ({name:
        value} of controller gains that are not tuned) ...

    Returns:
      Metrics, fields shaped () for gains (D,) or (P,) for (P, D); fitness includes rho ·
      effort. Compiled once per (model, P, N); new values of any number reuse the compiled
      rollout. Only the metrics leave the device.
    """
    values = _values(values, options)
    backend = resolve_backend(backend)
    t = make_task(task, scenario=scenario, dt=dt, **options)
    arr = check_values(values, t)
    noise_key = resolve_key(key, required=t.noisy)
    p = t.params()
    mesh = population_mesh(devices)
    batch = np.atleast_2d(arr)
    size = batch.shape[0]
    ndev = 1 if mesh is None else mesh.size
    guard_rollout("evaluate", t.num_steps(), -(-size // ndev), p.dt.dtype, noisy=t.noisy,
                  devices=ndev)
    if mesh is None:
        batch = jnp.asarray(batch, float_dtype())
    else:
        batch = pad_population(batch, mesh.size)
        batch = put(batch.astype(float_dtype()), population_sharding(mesh, 2))
    m = evaluate_jit(batch, p, noise_key, model=t.model, num_steps=t.num_steps(), noisy=t.noisy,
                     backend=backend, mesh=mesh if backend == "pallas" else None)
    m = gather(m, mesh)  # several processes: every one holds the whole population's metrics
    if arr.ndim == 1:
        return jax.tree.map(lambda a: a[0], m)
    if batch.shape[0] != size:
        m = jax.tree.map(lambda a: a[:size], m)
    return m


def simulate(values=None, scenario=None, dt=None, *, every: int = 1, task=None, key=None,
             **options) -> Trajectory:
    """Time series of a closed-loop run, for plots; same arguments as :func:`evaluate`.

    Samples are taken at the start of steps n = 0, every, 2·every, … (state at t_n and the
    torque applied over [t_n, t_n + dt)). Fields are (S,) for gains (D,) and (S, P) for (P, D).
    """
    if not isinstance(every, (int, np.integer)) or isinstance(every, bool) or every < 1:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    values = _values(values, options)
    t = make_task(task, scenario=scenario, dt=dt, **options)
    arr = check_values(values, t)
    noise_key = resolve_key(key, required=t.noisy)
    params = t.params()
    batch = jnp.asarray(np.atleast_2d(arr), float_dtype())
    guard_rollout("simulate", t.num_steps(), batch.shape[0], params.dt.dtype, noisy=t.noisy,
                  record=True)
    metrics, ys, time, x_d, y_d = _simulate_jit(
        batch, params, noise_key, model=t.model, num_steps=t.num_steps(),
        every=int(every), noisy=t.noisy,
    )
    if arr.ndim == 1:
        metrics = jax.tree.map(lambda a: a[0], metrics)
        ys = ys[:, :, 0]
    else:
        x_d = jnp.broadcast_to(x_d[:, None], ys[:, 0].shape)
        y_d = jnp.broadcast_to(y_d[:, None], ys[:, 0].shape)
    return Trajectory(t=time, x=ys[:, 0], y=ys[:, 1], psi=ys[:, 2], u=ys[:, 3], omega=ys[:, 4],
                      x_d=x_d, y_d=y_d, tau_r=ys[:, 5], tau_l=ys[:, 6],
                      distance_error=ys[:, 7], metrics=metrics)


def evaluate_ensemble(values=None, scenario=None, dt=None, *,
                      num_realisations: int = _ens.DEFAULT_HELDOUT, key=None, ranges=None,
                      uncertainty: bool = True, task=None, **options) -> dict:
    """Per-realisation metrics of gains (D,) or (P, D) over an ensemble; NumPy (K,) or (K, P).

    key: None (the fixed held-out ensemble, :func:`~ieho_jax.sim.ensemble.heldout_key`), an
      int seed or a key. dt defaults to the task's eval_dt (1e-3 s).
    ranges: {name: (lo, hi)} of the disturbance draws and (with ``uncertainty``, the
      default) the plant factors m_c, I_c, b (docs/model.md#model_uncertainty; the controller keeps
      the nominal g1, g2); ``uncertainty=False``: noise and disturbance only.
    options: make_task options (robot, disturbance (its widths), tau_max, noise, rho, ...);
      noise defaults to the objective's (off for "paper"), so pass the realistic noise for a
      realistic comparison. Includes ``chattering`` (total variation of both wheel torques,
      N·m).
    """
    num = _ens.check_ensemble(num_realisations, "num_realisations")
    ranges = _ens.check_ranges(ranges, uncertainty)
    values = _values(values, options)
    t = make_task(task, scenario=scenario, **options)
    t = t.replace(dt=t.eval_dt if dt is None else dt)
    arr = check_values(values, t)
    key = _ens.heldout_key() if key is None else resolve_key(key)
    params = t.params()
    _ens.check_ranges_cast(ranges, params.dt.dtype)
    batch = jnp.asarray(np.atleast_2d(arr), params.dt.dtype)
    guard_rollout("evaluate_ensemble", t.num_steps(), batch.shape[0], params.dt.dtype,
                  noisy=True, record=True, realisations=num,
                  fewer=("fewer {num_realisations}", "num_realisations"))
    out = _ens.ensemble_metrics(batch, params, key, model=t.model, num_steps=t.num_steps(),
                                num=num, ranges=ranges)
    out = {k: np.asarray(v) for k, v in out.items()}
    if arr.ndim == 1:
        out = {k: v[:, 0] for k, v in out.items()}
    return out


__all__ = ["evaluate", "evaluate_ensemble", "simulate"]
