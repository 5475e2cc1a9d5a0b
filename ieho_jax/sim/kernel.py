"""The whole rollout as one Pallas kernel: the time loop inside, the state in registers.

On a GPU, :func:`~ieho_jax.sim.rollout.rollout`'s ``lax.scan`` launches the fused kernels of
its body again at every one of the 12,600 steps of a 63 s run, so the run is bound by launch
latency. :func:`pallas_rollout` instead runs the time loop *inside* one kernel: the grid is
over blocks of candidates, each program keeps its block's state (plant, controller, metric
accumulators: about 20 floats per candidate) in registers for every step and writes it once.

One copy of the maths. The kernel calls the same :func:`~ieho_jax.sim.rollout.make_step_core`
the scan does (one control sample: the controller, then its m plant steps; sampled-data
control, docs/model.md#sampled_data, runs in the kernel as two nested loops), built from the
same task (plant, controller, scenario, objective settings); the
initial state (:func:`~ieho_jax.sim.rollout.initial_carry`), the per-step inputs shared by the
population (:func:`~ieho_jax.sim.rollout.reference_table`: reference, disturbance, peak mask
and the measurement noise) and the metrics (:func:`~ieho_jax.sim.rollout.finalise`) are
computed by the XLA code around the kernel, exactly as the scan path computes them. The noise
is therefore *passed in*: the same key gives the same noise sequence on both backends.

Lowering: Triton (``jax.experimental.pallas.triton``). It lowers ``fori_loop`` to a real loop
and has every primitive of the step (sin, cos, tanh, sqrt, sign, select); it runs on every
CUDA GPU JAX supports (Mosaic GPU, the default GPU lowering of recent JAX, needs Hopper or
newer and has no ``sqrt``). Off a GPU the same kernel runs in Pallas interpret mode: slow, for
checking correctness (a warning says so once).

Not supported by the kernel (refused with an error naming the option): trajectories
(``simulate``: use the scan) and the smooth surrogate (gradients: ``jax.grad`` does not go
through the kernel). Everything else is: every controller, scenario, disturbance, noise,
torque limit, effort weight, model mismatch and the robust ensembles (``vmap`` over
realisations adds a grid axis).
"""

from __future__ import annotations

import math
import warnings
from functools import partial
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.physics.fastmath import plain
from ieho_jax.sim.rollout import (
    Metrics,
    Model,
    finalise,
    initial_carry,
    make_step_core,
    needs_compensation,
    reference_table,
    rollout,
    stack_state,
    unstack_carry,
    value_columns,
)
from ieho_jax.util.errors import ParameterError, caller_stacklevel

if TYPE_CHECKING:  # the traced numbers are declared by the task's settings
    from ieho_jax.sim.task import RolloutParams

#: The rollout backends: "xla" (the ``lax.scan``), "pallas" (the kernel) and "auto".
BACKENDS = ("auto", "xla", "pallas")
#: The default backend everywhere: the kernel on a GPU, the scan elsewhere.
DEFAULT_BACKEND = "auto"
MAX_BLOCK = 128  # candidates per program on a GPU (4 warps of 32 threads)
_WARNED = set()


def check_backend(backend, name: str = "backend") -> str:
    """One of :data:`BACKENDS` (case-insensitive), or a one-line ValueError."""
    if isinstance(backend, str) and backend.lower() in BACKENDS:
        return backend.lower()
    raise ParameterError(f"{{{name}}} must be one of {', '.join(BACKENDS)}, got {backend!r}",
                         name)


def on_gpu() -> bool:
    """Whether JAX's default backend is a GPU (CUDA or ROCm)."""
    return jax.default_backend() in ("gpu", "cuda", "rocm")


def resolve_backend(backend=DEFAULT_BACKEND, *, needs_gradients: bool = False,
                    records: bool = False, name: str = "backend") -> str:
    """The backend a run uses: "xla" or "pallas".

    "auto" picks the kernel on a GPU and the scan elsewhere (and the scan for what the kernel
    cannot do: gradients, recorded trajectories). An explicit "pallas" for those is an error;
    an explicit "pallas" off a GPU runs in interpret mode and says so once.
    """
    backend = check_backend(backend, name)
    if backend == "auto":
        return "pallas" if on_gpu() and not needs_gradients and not records else "xla"
    if backend == "pallas":
        if needs_gradients:
            raise ParameterError(f"{{{name}}}='pallas' has no gradients (the smooth surrogate "
                                 f"runs in the scan): use {{{name}}}='xla' or 'auto' for gradient "
                                 "tuning", name)
        if records:
            raise ParameterError(f"{{{name}}}='pallas' returns metrics only, not trajectories: "
                                 f"use {{{name}}}='xla' or 'auto'", name)
        if not on_gpu() and "interpret" not in _WARNED:
            _WARNED.add("interpret")
            warnings.warn(f"{name}='pallas' on {jax.default_backend()}: the kernel runs in "
                          "Pallas interpret mode (slow; for checking correctness)", stacklevel=3)
    return backend


def resolve_for(backend, supported, what: str, **kwargs) -> str:
    """:func:`resolve_backend` for a value (an objective) that runs on the backends
    ``supported``: "auto" falls back to the scan where the value lacks the kernel, and says
    so once per value (a warning); an explicit backend is left to the value to refuse."""
    resolved = resolve_backend(backend, **kwargs)
    if resolved != "xla" and check_backend(backend) == "auto" and resolved not in supported:
        if ("auto", what) not in _WARNED:
            _WARNED.add(("auto", what))
            warnings.warn(f"backend='auto': {what} does not support the {resolved!r} kernel "
                          f"(it runs on {', '.join(supported)}); using the scan ('xla')",
                          stacklevel=caller_stacklevel())
        return "xla"
    return resolved


def check_resolved(backend) -> str:
    """A backend after :func:`resolve_backend`: "xla" or "pallas" ("auto" is not)."""
    if backend not in ("xla", "pallas"):
        raise ValueError(f"backend must be resolved to 'xla' or 'pallas' here, got {backend!r}")
    return backend


def _next_pow2(n: int) -> int:
    return 1 << max(0, math.ceil(math.log2(max(n, 1))))


def block_size(num: int, interpret: bool) -> int:
    """Candidates per program: a power of two. Interpret mode runs the programs one after the
    other, so it takes few large blocks; a GPU wants many programs (one per SM at least), so
    small populations get blocks of 32 (one warp) and large ones up to :data:`MAX_BLOCK`."""
    if interpret:
        return min(_next_pow2(num), 256)
    if num <= 32 * 256:
        return 32
    return 64 if num <= 64 * 512 else MAX_BLOCK


class _Scalars(tuple):
    """A vector parameter inside the kernel: its elements as loaded scalars (static indices)."""


def _flat_params(p: RolloutParams):
    leaves, tree = jax.tree.flatten(p)
    dtype = jnp.result_type(p.dt)
    shapes = [np.shape(leaf) for leaf in leaves]
    flat = [jnp.ravel(jnp.asarray(leaf, dtype)) for leaf in leaves]
    vec = jnp.concatenate(flat) if flat else jnp.zeros((0,), dtype)
    vec = jnp.pad(vec, (0, _next_pow2(vec.shape[0]) - vec.shape[0]))  # Triton: power-of-two refs
    return vec, tree, shapes


def _load_params(ref, tree, shapes) -> RolloutParams:
    leaves, offset = [], 0
    for shape in shapes:
        count = int(np.prod(shape, dtype=int))
        if shape == ():
            leaves.append(ref[offset])
        else:
            if len(shape) != 1:  # pragma: no cover - no such parameter today
                raise ValueError(f"the Pallas kernel takes scalar or 1-D parameters, got {shape}")
            leaves.append(_Scalars(ref[offset + j] for j in range(count)))
        offset += count
    return jax.tree.unflatten(tree, leaves)


def pallas_rollout(values, p: RolloutParams, model: Model, num_steps: int, noise_key=None, *,
                   noisy: bool = True, block: int | None = None, unroll: int = 1,
                   interpret: bool | None = None, num_warps: int | None = None) -> Metrics:
    """:func:`~ieho_jax.sim.rollout.rollout`'s metrics, from one Pallas kernel.

    values: (P, D); the population is padded (repeating its last row) to a multiple of the
    block size and the padding dropped from the metrics. block: candidates per program (a
    power of two; default :func:`block_size`); unroll: control samples per loop iteration
    (unrolled by hand: Triton refuses ``unroll`` inside kernels); interpret: None runs the
    kernel compiled on a GPU and interpreted elsewhere. Traceable (inside ``jit``/``vmap``).
    """
    if interpret is None:
        interpret = not on_gpu()
    if noise_key is None:
        noise_key = jax.random.key(0)
    values = jnp.asarray(values)
    size = values.shape[0]
    block = block_size(size, interpret) if block is None else int(block)
    if block < 1 or block & (block - 1):
        raise ValueError(f"block must be a power of two, got {block}")
    unroll = int(unroll)
    if unroll < 1:
        raise ValueError(f"unroll must be a positive integer, got {unroll}")
    padded = -(-size // block) * block
    if padded != size:
        values = jnp.concatenate([values, jnp.repeat(values[-1:], padded - size, axis=0)])

    compensated = needs_compensation(num_steps, p.dt.dtype)  # Kahan sums, as the scan
    table = reference_table(model, num_steps, p, noise_key, noisy)
    state0 = unstack_carry(initial_carry(values, model, p, tuple(a[0] for a in table.sample[:4]),
                                         compensated))
    leaves0, state_tree = jax.tree.flatten(state0)
    columns = value_columns(values)
    pvec, p_tree, p_shapes = _flat_params(p)
    xs = table.sample + table.plant
    n_cols, n_leaves, n_xs = len(columns), len(leaves0), len(xs)
    n_sample = len(table.sample)
    m = model.substeps  # plant steps per control sample
    num_samples = num_steps // m
    main = num_samples // unroll

    def kernel(*refs):
        col_refs = refs[:n_cols]
        leaf_refs = refs[n_cols:n_cols + n_leaves]
        xs_refs = refs[n_cols + n_leaves:n_cols + n_leaves + n_xs]
        sample_refs, plant_refs = xs_refs[:n_sample], xs_refs[n_sample:]
        par_ref = refs[n_cols + n_leaves + n_xs]
        out_refs = refs[n_cols + n_leaves + n_xs + 1:]
        with plain():  # no fusions to steer inside a kernel (see fastmath)
            params = _load_params(par_ref, p_tree, p_shapes)
            cols = tuple(r[...] for r in col_refs)
            core = make_step_core(cols, model, params, noisy=noisy, compensated=compensated)
            state = jax.tree.unflatten(state_tree, [r[...] for r in leaf_refs])

            def advance(k, st):  # one control sample: the controller, then m plant steps
                st, _ = core(st, tuple(r[k] for r in sample_refs),
                             lambda j: tuple(r[k * m + j] for r in plant_refs))
                return st

            def body(i, st):
                for u in range(unroll):
                    st = advance(i * unroll + u, st)
                return st

            state = jax.lax.fori_loop(0, main, body, state)
            if main * unroll < num_samples:
                state = jax.lax.fori_loop(main * unroll, num_samples, advance, state)
            for r, v in zip(out_refs, jax.tree.leaves(state)):
                r[...] = v

    from jax.experimental import pallas as pl

    lane = pl.BlockSpec((block,), lambda i: (i,))
    whole = lambda a: pl.BlockSpec(a.shape, lambda i: (0,) * a.ndim)  # noqa: E731
    in_specs = ([lane] * n_cols + [lane] * n_leaves + [whole(a) for a in xs] + [whole(pvec)])
    out_shape = [jax.ShapeDtypeStruct((padded,), leaf.dtype) for leaf in leaves0]
    kwargs = {}
    if not interpret:
        from jax.experimental.pallas import triton as pltriton

        warps = max(1, min(block // 32, 8)) if num_warps is None else int(num_warps)
        kwargs["compiler_params"] = pltriton.CompilerParams(num_warps=warps, num_stages=1)
    call = pl.pallas_call(kernel, out_shape=out_shape, grid=(padded // block,),
                          in_specs=in_specs, out_specs=[lane] * n_leaves,
                          interpret=interpret, name="ieho_rollout", **kwargs)
    finals = call(*columns, *leaves0, *xs, pvec)
    state = jax.tree.unflatten(state_tree, list(finals))
    metrics = finalise(stack_state(state), model, num_steps, p)
    if padded != size:
        metrics = jax.tree.map(lambda a: a[:size], metrics)
    return metrics


def rollout_metrics(values, p: RolloutParams, model: Model, num_steps: int, noise_key=None, *,
                    noisy: bool = True, backend: str = "xla") -> Metrics:
    """The metrics of a rollout on a resolved backend ("xla": the scan; "pallas": the kernel)."""
    if check_resolved(backend) == "pallas":
        return pallas_rollout(values, p, model, num_steps, noise_key, noisy=noisy)
    return rollout(values, p, model, num_steps, noise_key, noisy=noisy)[0]


@partial(jax.jit, static_argnames=("model", "num_steps", "noisy", "block", "unroll",
                                   "interpret"))
def pallas_rollout_jit(values, p, noise_key, *, model, num_steps, noisy=True, block=None,
                       unroll=1, interpret=None):
    """:func:`pallas_rollout` compiled (one program per model, P, N and kernel settings)."""
    return pallas_rollout(values, p, model, num_steps, noise_key, noisy=noisy, block=block,
                          unroll=unroll, interpret=interpret)


__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "block_size",
    "check_backend",
    "check_resolved",
    "on_gpu",
    "pallas_rollout",
    "pallas_rollout_jit",
    "resolve_backend",
    "rollout_metrics",
]
