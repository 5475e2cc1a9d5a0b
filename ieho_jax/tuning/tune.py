""":func:`tune`: one optimiser run on one task, its winner re-evaluated and reported.

Three kinds of algorithm share the run engine (:mod:`ieho_jax.tuning.engine`):

* a metaheuristic (a registered name such as "ieho", or a strategy factory): its scanned run
  on the exact fitness;
* a gradient optimiser (an optax name such as "adam", or an ``optax.GradientTransformation``):
  projected multi-start descent of the smooth surrogate, whose per-start bests are then
  re-scored with the exact model (``best_fitness`` is always exact);
* the hybrid "ieho+<optax name>" (:mod:`ieho_jax.optimizers.hybrid`): the composition of an
  IEHO run and a gradient run started from its best points.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Mapping, Sequence

import jax
import numpy as np

from ieho_jax.optimizers import gradient as _grad
from ieho_jax.optimizers import hybrid as _hybrid
from ieho_jax.optimizers.registry import check_algorithm_identity
from ieho_jax.sharding import num_devices
from ieho_jax.sim import ensemble as _ens
from ieho_jax.sim.api import evaluate_ensemble
from ieho_jax.sim.constraints import check_constraints
from ieho_jax.sim.kernel import DEFAULT_BACKEND
from ieho_jax.sim.objectives import single_rollout_fitness
from ieho_jax.sim.task import Task, make_task, task_options
from ieho_jax.tuning import checkpoint as _ckpt
from ieho_jax.tuning import compat, engine, reliability
from ieho_jax.tuning import pareto as _pareto
from ieho_jax.tuning import restarts as _restarts
from ieho_jax.tuning.budget import Budget
from ieho_jax.util.checks import check_int, check_real, float_dtype, jsonable, unavailable_as_none
from ieho_jax.util.errors import ParameterError, ParameterTypeError
from ieho_jax.util.plugins import import_modules, with_imports
from ieho_jax.util.progress import progress_callback


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """Outcome of :func:`tune`.

    ``best_solution`` holds one value per tuned parameter, in ``tuned`` order (for the default
    STSM task the gains (k1, λ, k2); with ``tuned=(..., "k_x")`` a kinematic constant too;
    ``best_gains`` is its earlier name). ``metrics`` are the metrics (docs/model.md#metrics)
    of ``best_solution`` re-evaluated at the task's ``eval_dt`` (1e-3 s) on the tuning
    scenario with the objective's options; ``peak_error`` is None (null in JSON) when
    T < 15 s. ``wall_time_s`` is the whole call; ``compile_time_s`` the part spent compiling
    (0 when every program came from the cache); ``run_time_s`` the generations alone.
    ``config`` holds every argument needed to
    rerun: ``tune(**result.config)``.
    """

    algorithm: str
    scenario: str
    objective: str
    seed: int
    best_solution: tuple  # one value per tuned name
    best_fitness: float  # best-so-far fitness at the tuning dt
    history: tuple  # (G,) best-so-far fitness after each generation, non-increasing
    metrics: dict  # metric name -> float (diverged -> bool)
    wall_time_s: float
    compile_time_s: float
    run_time_s: float
    num_devices: int
    num_evaluations: int
    config: dict
    # objective="robust": {"heldout": n, "risk", "cvar_alpha", metric: {mean, worst, cvar}}
    # over the fixed held-out realisations (ieho_jax.sim.ensemble) at eval_dt; None otherwise.
    robust_metrics: dict | None = None
    controller: str = "stsm"
    tuned: tuple = ("k1", "lam", "k2")
    backend: str = "xla"  # the rollout backend that ran the generations ("xla" or "pallas")
    # The winner's fitness at the tuning step and at eval_dt (same fixed noise key), their
    # relative difference and whether it exceeds 2 % (engine.discretisation_check); None
    # when eval_dt equals dt.
    discretisation: dict | None = None
    # {tuned name: "lower" | "upper"} of the best values on (within reliability.BOUND_RTOL
    # of the box width of) a bound of the search box: the box decided them; {} when none.
    on_bound: dict = dataclasses.field(default_factory=dict)
    # A noisy objective (noise or an ensemble): the tuning fitness of the best values on
    # ``reevaluations`` fresh noise keys at the tuning dt (reliability.reevaluate: "mean",
    # "ci95", "std", "n", "dt", "seed"); None for a noise-free one (its fitness is exact).
    reevaluation: dict | None = None
    # With constraints= (metric bounds, docs/model.md#constraints): {"bounds", "rule":
    # "feasibility", "violation", "feasible"} of the winner at eval_dt; None without.
    constraints: dict | None = None

    @property
    def unbiased_fitness(self) -> float:
        """The winner's fitness without the optimism of a minimum over noisy evaluations:
        the re-evaluated mean for a noisy objective, else ``best_fitness`` (exact)."""
        r = self.reevaluation
        return self.best_fitness if r is None else r["mean"]

    @property
    def bound_warning(self) -> str | None:
        """One line naming the best values on a bound of the search box and how to widen it
        (None when none is)."""
        if not self.on_bound:
            return None
        from ieho_jax.tuning.reliability import bound_warning

        return bound_warning(make_task(self.config["task"]), self.best_solution,
                             self.on_bound)

    @property
    def discretisation_warning(self) -> str | None:
        """One line when the winner's fitness moves by more than 2 % from the tuning step to
        eval_dt (the tuner may be exploiting the integration step), else None."""
        d = self.discretisation
        if not d or not d["flagged"]:
            return None
        task = self.config.get("task", {})
        hint = ("a smaller --dt" if task.get("control_dt") else
                f"--control-dt {d['dt']:g} (the controller at its own rate, the plant finer) "
                "or a smaller --dt")
        return (f"the winner's fitness is {d['fitness_at_dt']:.6g} at the tuning step dt = "
                f"{d['dt']:g} s but {d['fitness_at_eval_dt']:.6g} at eval_dt = "
                f"{d['eval_dt']:g} s ({100 * d['relative_difference']:.1f} % apart, more "
                f"than {100 * engine.DISCRETISATION_RTOL:g} %): the tuner may be exploiting "
                f"the integration step; try {hint}")

    @property
    def best_values(self) -> dict:
        """The best point as a dict ``{tuned name: value}``."""
        return dict(zip(self.tuned, self.best_solution))

    @property
    def best_gains(self) -> tuple:
        """The earlier name of ``best_solution`` (it holds kinematic constants too when they
        are tuned)."""
        return self.best_solution

    def to_dict(self) -> dict:
        """Plain JSON-serialisable dict (lists for tuples); the best point under the key
        ``best_gains``, as every earlier version wrote it."""
        out = dataclasses.asdict(self)
        out["metrics"] = unavailable_as_none(dict(self.metrics))
        out = {("best_gains" if k == "best_solution" else k): v for k, v in out.items()}
        out["best_gains"] = list(self.best_solution)
        out["history"] = list(self.history)
        out["tuned"] = list(self.tuned)
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> "TuneResult":
        """The result of a :meth:`to_dict` (a ``result.json``), also one written by an earlier
        version: keys it lacks take their defaults (``on_bound`` {}, ``reevaluation`` None,
        ...), keys this version does not know (``files``) are ignored."""
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in data.items() if k in known}
        kw["best_solution"] = tuple(data["best_gains"] if "best_gains" in data
                                    else data["best_solution"])
        for k in ("history", "tuned"):
            if k in kw:
                kw[k] = tuple(kw[k])
        kw["on_bound"] = dict(kw.get("on_bound") or {})
        return cls(**kw)


def tune_config(plan: engine.Plan, seed: int, imports: Sequence[str] = (), **extra) -> dict:
    """The JSON config of a run: ``tune(**config)`` reruns it. ``imports``: the user modules
    imported for it (recorded under ``"imports"`` only when there are some).

    An optimiser that is not the built-in of its name is identified by its fingerprint too
    (``algorithm_fingerprint``; ``tune`` refuses a config whose optimiser is not the one
    registered under that name now), as the task's values are (:meth:`Task.to_config`).
    """
    identity = {} if plan.identity is None else {"algorithm_fingerprint": plan.identity}
    return with_imports(jsonable({
        "algorithm": plan.algorithm,
        **identity,
        "population_size": plan.population_size,
        "num_generations": plan.num_generations,
        "seed": seed,
        "hyperparams": plan.hyper_record,
        "task": plan.task.to_config(),
        **extra,
    }), imports)


def _split_options(options: Mapping, hyperparams) -> tuple[dict, dict]:
    """(task options, hyper-parameters) of tune's keywords: the task's settings, and every
    other name a hyper-parameter of the algorithm."""
    task_opts, rest = task_options(dict(options))
    if hyperparams is not None and not isinstance(hyperparams, Mapping):  # "" or [] is no dict
        raise ParameterTypeError(f"{{hyperparams}} must be a dict of hyper-parameter values "
                                 f"(or None), got {type(hyperparams).__name__} "
                                 f"{hyperparams!r:.60}", "hyperparams")
    hp = dict(hyperparams or {})
    overlap = set(hp) & set(rest)
    if overlap:
        raise ValueError(f"hyper-parameter(s) {sorted(overlap)} given twice")
    hp.update(rest)
    return compat.tune_options(task_opts, hp)


def tune(
    algorithm="ieho",
    scenario=None,
    objective=None,
    population_size: int | None = None,
    num_generations: int | None = None,
    seed: int | None = None,
    dt: float | None = None,
    bounds=None,
    *,
    budget: Budget | None = None,
    task=None,
    eval_dt: float | None = None,
    hyperparams: Mapping[str, Any] | None = None,
    progress: bool | Callable | None = None,
    devices=None,
    checkpoint=None,
    checkpoint_every: int | None = None,
    backend: str = DEFAULT_BACKEND,
    imports: Sequence[str] | None = None,
    objectives: Sequence[str] | None = None,
    constraints: Mapping[str, float] | None = None,
    reference_point: Sequence[float] | None = None,
    max_evaluations: int | None = None,
    **options,
) -> TuneResult:
    """Tune a controller's parameters with one optimiser run (docs/model.md#optimisers).

    Args:
      algorithm: "ieho" (default), "eho", "pso", "gwo", the reference optimisers "cmaes",
        "de", "random", a registered name or a strategy factory; gradient tuning through
        the smooth surrogate: "adam" or any optax optimiser name (or an
        ``optax.GradientTransformation``), population_size = starts, num_generations =
        steps; "ieho+adam" (the hybrid), options learning_rate, space, hybrid_fraction,
        refine_top_k, grad_cost.
      scenario: tuning scenario ("scenario1", the circle, by default), a name or a Scenario.
      objective: "paper" (ISE_x + ISE_y, eq. 28, the default), "realistic"
        (docs/model.md#realistic_objective), "robust" (the realistic fitness over an ensemble of
        noise/disturbance realisations), a registered name or an Objective.
      population_size: P (Table 3: 400); num_generations: G (60). Cost: P·G rollouts.
      seed: int seed of the run (initial population, updates, per-generation noise keys; 0).
      budget: a :class:`~ieho_jax.tuning.budget.Budget` (P, G and the seed as one value);
        population_size, num_generations and seed given as well override it.
      dt: tuning Euler step, s (5e-3).
      bounds: None (the defaults of docs/model.md#search_space), {name: (lower, upper)}
        overrides, or (lower (D,), upper (D,)) in ``tuned`` order.
      task: a Task (or task config dict) to tune; the other arguments override it.
      scale (a keyword among ``**options``): the search scale per tuned name, e.g.
        ``scale={"k1": "log"}``: the optimiser searches log10 of that parameter's box (lower
        bound > 0; docs/model.md#search_scale). ``best_solution`` and every metric are in
        natural units whatever the scale.
      eval_dt: step of the final re-evaluation of the best point, s (1e-3).
      hyperparams: the algorithm's numeric hyper-parameters (IEHO: gamma, beta, r0; EHO:
        alpha, beta; PSO: w, c1, c2, vmax_fraction; DE: F, CR; CMA-ES: sigma0, bound_penalty; GWO
        and random: none; defaults Table 3 and docs/model.md#reference_optimisers) and static
        options (num_clans, elitism, clan_layout, ...); they may also be given as keywords.
      progress: None/False (silent), True (a tqdm bar on stderr) or a callable
        ``progress(done_generations, num_generations, best_fitness)`` called between chunks.
      devices: None (all local devices), an int n or a list: the population is split over them.
      checkpoint: None or a ``.npz`` path: the optimiser's carry is saved there (atomically)
        between chunks, and a call finding a checkpoint of the same run resumes from it; the
        result is bitwise identical to an uninterrupted run (same seed, same devices).
      checkpoint_every: save at the first chunk boundary >= this many generations after the
        last save (None: every chunk); the finished run is always saved.
      backend: rollouts by "xla" (one ``lax.scan`` over time steps), "pallas" (the whole
        time loop in one Pallas kernel, :mod:`ieho_jax.sim.kernel`; off a GPU it runs in
        interpret mode, slow) or "auto" (default: pallas on a GPU, xla elsewhere and for
        gradient algorithms, which need the scan). An execution choice: it is not part of
        ``config``, and the result records it in ``backend``.
      imports: names of modules to import first (they register user controllers, scenarios,
        objectives or optimisers; :mod:`ieho_jax.util.plugins`); recorded in ``config``, so
        ``tune(**result.config)`` imports them again.
      objectives: with algorithm "nsga2", two or three metric names (``ise`` = ISE_x +
        ISE_y, or any metric: ``effort``, ``max_torque``, ``peak_error``, ...): the run is
        multi-objective and returns a :class:`~ieho_jax.tuning.pareto.ParetoResult`, the
        Pareto set (docs/model.md#nsga2).
      constraints: hard metric bounds ``{metric: bound}``, e.g. ``{"max_torque": 20.0}``,
        feasible when every metric <= its bound: constraint-domination in NSGA-II, Deb's
        feasibility rule for every single-objective optimiser (docs/model.md#constraints;
        single-rollout objectives, not gradient algorithms).
      reference_point: the hypervolume's reference point of a multi-objective run (M
        numbers; default 1.1 x the front's nadir).
      max_evaluations: the evaluation budget: required by "ipop-cmaes" / "bipop-cmaes" (the
        total over all restarts; population_size is the first run's λ0, default
        ``4 + ⌊3 ln D⌋``; docs/model.md#restart_cma_es), else ``G = max_evaluations // P``.
      **options: every setting of :class:`~ieho_jax.Task` (``controller``, ``tuned``, ``T``,
        ``tau_max``, ``noise``, ``rho``, ... and the objective's own settings, e.g. the robust
        objective's ``ensemble``; see the Task's table) — and hyper-parameters of the
        algorithm (any other name).

    Returns:
      TuneResult (a :class:`~ieho_jax.tuning.pareto.ParetoResult` with ``objectives``). All
      input is checked before anything compiles. Noise (if any) is drawn
      afresh each generation while tuning; the final metrics use one fixed noise sequence
      (key ``engine.EVAL_NOISE_SEED``), the same for every call.
    """
    t0 = time.perf_counter()
    imports = import_modules(imports)  # before any name is looked up in a registry
    if "algorithm_fingerprint" in options:  # a config's record of a user optimiser
        check_algorithm_identity(algorithm, options.pop("algorithm_fingerprint"))
    task_opts, hp = _split_options(options, hyperparams)
    the_task = make_task(task, scenario=scenario, objective=objective, dt=dt, bounds=bounds,
                          eval_dt=eval_dt, **task_opts)
    if _restarts.is_restart_algorithm(algorithm):
        if objectives is not None or constraints or reference_point is not None:
            raise ParameterError(f"{{objectives}}, {{constraints}} and {{reference_point}} do "
                                 f"not apply to {algorithm!r} (a single-objective restart "
                                 "run without constraints)", "objectives", "algorithm")
        if checkpoint is not None:
            raise ValueError("checkpoint is not supported for restart algorithms (a restart "
                             "run is short: rerun it)")
        n = _restarts.check_restart_budget(algorithm, num_generations, max_evaluations)
        guard_report(the_task)
        return _tune_restart(algorithm, the_task, population_size, n,
                             (budget.seed if budget is not None else 0) if seed is None
                             else seed, hp, progress, t0, imports, backend)
    if max_evaluations is not None:
        num_generations = _restarts.fixed_generations(
            Budget.of(budget, population_size=population_size).population_size,
            num_generations, max_evaluations)
    budget = Budget.of(budget, population_size=population_size,
                       num_generations=num_generations,
                       seeds=None if seed is None else (seed,))
    if len(budget.seeds) != 1:
        raise ParameterError(f"tune runs one seed; the {{budget}} holds {len(budget.seeds)} "
                             "(compare and sweep run several)", "budget")
    seed = budget.seed
    multi = objectives is not None
    if (multi or reference_point is not None) and (
            not isinstance(algorithm, str) or algorithm.lower() not in _pareto.MULTI_OBJECTIVE):
        raise ParameterError(f"{{objectives}} and {{reference_point}} apply to "
                             f"{', '.join(_pareto.MULTI_OBJECTIVE)}, not {algorithm!r}",
                             "objectives", "algorithm")
    names, cons = (_pareto.check_multi_task(the_task, objectives, constraints) if multi else
                   ((), check_constraints(constraints, the_task.T)))
    if cons and not multi and (_grad.is_gradient_algorithm(algorithm) or
                               the_task.objective.fitness is not single_rollout_fitness):
        raise ParameterError(f"{{constraints}} apply to the metaheuristics on a single-rollout "
                             f"objective (paper, realistic, hardware), not {algorithm!r} on "
                             f"{the_task.objective.name!r}", "constraints")
    backend = engine.task_backend(backend, the_task,
                                  needs_gradients=_grad.is_gradient_algorithm(algorithm))
    if _grad.is_gradient_algorithm(algorithm):
        if checkpoint is not None:
            raise ValueError("checkpoint is not supported for gradient algorithms")
        guard_report(the_task)
        return _tune_gradient(algorithm, the_task, budget.population_size,
                              budget.num_generations, seed, hp, progress, t0, imports)
    if multi and devices not in (None, 1):
        raise ParameterError("{objectives}: multi-objective runs use one device; leave "
                             "{devices} unset", "objectives", "devices")
    plan = engine.plan_strategy(algorithm, the_task, budget.population_size,
                                budget.num_generations, hp, 1 if multi else devices, backend)
    if multi:
        if checkpoint is not None:
            raise ParameterError("{checkpoint} is not supported with {objectives}",
                                 "checkpoint", "objectives")
        return _pareto.tune_pareto(plan, names, cons, seed, reference_point, t0, progress,
                                   config_fn=lambda p, s, **x: tune_config(p, s, imports, **x))
    plan = plan._replace(constraints=cons)
    engine.guard_run(plan)
    guard_report(the_task)
    saver = _ckpt.for_tune(checkpoint, checkpoint_every, plan, seed)
    callback, close = progress_callback(progress, f"{plan.algorithm} {the_task.scenario.name}")
    try:
        state, history, compile_s, run_s = engine.run_generations(
            plan, jax.random.key(seed), callback, saver)
    finally:
        close()
    best = engine.natural(plan, state.best_solution)
    return _result(plan, seed, best, float(state.best_fitness), history, compile_s, run_s, t0,
                   plan.population_size * plan.num_generations, num_devices(plan.mesh),
                   tune_config(plan, seed, imports,
                               **({"constraints": dict(cons)} if cons else {})))


def _result(plan, seed, best, best_fitness, history, compile_s, run_s, t0, evaluations,
            devices, config) -> TuneResult:
    task = plan.task
    (metrics,), eval_compile_s = engine.evaluate_values(best[None], task, backend=plan.backend)
    disc = None
    if task.eval_dt != task.dt:
        # A noise-free single-rollout task: the tuning fitness is the winner's fitness at dt.
        exact = (not plan.noisy and task.objective.fitness is single_rollout_fitness
                 and not plan.constraints)
        disc = engine.discretisation_check(best, task, metrics,
                                           best_fitness if exact else None, plan.backend)
        eval_compile_s += disc.pop("compile_time_s")
    ensemble = task.objective.ensemble
    robust_metrics = robust_report(best, task) if ensemble is not None else None
    (reevaluation,), c = reliability.reevaluate(best[None], task, with_compile_time=True)
    eval_compile_s += c
    return TuneResult(
        algorithm=plan.algorithm,
        scenario=task.scenario.name,
        objective=task.objective.name,
        seed=seed,
        best_solution=tuple(float(v) for v in best),
        best_fitness=best_fitness,
        history=tuple(float(v) for v in history),
        metrics=metrics,
        wall_time_s=time.perf_counter() - t0,
        compile_time_s=compile_s + eval_compile_s,
        run_time_s=run_s,
        num_devices=devices,
        num_evaluations=int(round(evaluations)),
        config=config,
        robust_metrics=robust_metrics,
        controller=task.controller.name,
        tuned=tuple(task.tuned),
        backend=plan.backend,
        discretisation=disc,
        on_bound=reliability.bound_report(best, task),
        reevaluation=reevaluation,
        constraints=(_pareto.constraint_report(metrics, plan.constraints)
                     if plan.constraints else None),
    )


def _tune_restart(algorithm, task: Task, population_size, max_evaluations, seed, hp,
                  progress, t0, imports, backend) -> TuneResult:
    """ipop-cmaes / bipop-cmaes (:mod:`ieho_jax.tuning.restarts`); compile time is inside
    ``run_time_s`` (each restart compiles its padded size on first use)."""
    backend = engine.task_backend(backend, task)
    callback, close = progress_callback(progress, f"{algorithm} {task.scenario.name}")
    try:
        out = _restarts.run_restart(algorithm, task, population_size, max_evaluations, seed,
                                    hp, callback, backend)
    finally:
        close()
    plan = out["plan"]
    config = tune_config(plan._replace(num_generations=None), seed, imports,
                         max_evaluations=max_evaluations, restarts=out["restarts"])
    return _result(plan, seed, out["best"], out["best_fitness"], out["history"], 0.0,
                   out["run_s"], t0, out["evaluations"], 1, config)


def guard_report(task: Task) -> None:
    """Refuse, before the run compiles, a final report (:func:`_result`) that would not fit."""
    ensemble = task.objective.ensemble
    engine.guard_reports(task, 1, heldout=None if ensemble is None else ensemble.heldout)
    reliability.guard_reevaluation(task, 1)


def robust_report(best, task: Task) -> dict:
    """Mean, worst and CVaR of every metric of ``best`` over the fixed held-out ensemble of
    the task's ensemble objective (its ``Objective.ensemble`` settings)."""
    ens = task.objective.ensemble
    uncertainty = ens.has_uncertainty
    per = evaluate_ensemble(best, task=task, dt=task.eval_dt, num_realisations=ens.heldout,
                            ranges=ens.to_config()["ranges"], uncertainty=uncertainty)
    alpha = ens.cvar_alpha
    out = {"heldout": ens.heldout, "risk": ens.risk, "cvar_alpha": alpha,
           "eval_dt": task.eval_dt, "uncertainty": uncertainty}
    out.update(_ens.summarize(per, alpha))
    out["objective"] = float(np.asarray(_ens.aggregate(per["fitness"], ens.risk, alpha)))
    return out


def _tune_gradient(algorithm, task: Task, population_size, num_generations, seed, hp,
                   progress, t0, imports=()) -> TuneResult:
    """adam / any optax optimiser / "ieho+<optax>": see the module docstring.

    adam etc.: ``population_size`` starts, ``num_generations`` gradient steps; cost
    ``grad_cost * P * G + P`` forward-equivalents. ieho+adam: IEHO with ``P`` elephants for
    ``G1 = hybrid_fraction * G`` generations, then ``refine_top_k`` starts refined with the
    steps the remaining ``P * (G - G1)`` forward-equivalents buy; the IEHO best is kept unless
    a refined candidate is better on the exact fitness. History: best-so-far per IEHO
    generation, then per gradient step.
    """
    hybrid, opt_name = _grad.split_algorithm(algorithm)
    label = (_grad.HYBRID_PREFIX if hybrid else "") + (opt_name if isinstance(opt_name, str)
                                                       else "optax")
    population_size = check_int("population_size", population_size, 2 if hybrid else 1)
    num_generations = check_int("num_generations", num_generations, 2 if hybrid else 1)
    opts, ieho_hp = gradient_options(hp, hybrid)
    tx = _grad.resolve_optimizer(opt_name, opts["learning_rate"])
    key = jax.random.key(seed)
    compile_s = run_s = 0.0
    history: list = []
    record: dict = {}
    starts = first_best = None
    evaluations = 0.0
    if hybrid:
        g1, steps = _hybrid.refine_budget(population_size, num_generations,
                                          opts["hybrid_fraction"], opts["refine_top_k"],
                                          opts["grad_cost"])
        first = engine.plan_strategy(_hybrid.FIRST, task, population_size, g1, ieho_hp)
        record = dict(first.hyper_record)
        callback, close = progress_callback(progress, f"{label} {task.scenario.name} (ieho)")
        try:
            st, h, compile_s, run_s = engine.run_generations(first, key, callback)
        finally:
            close()
        history.extend(np.asarray(h, float).tolist())
        k = min(opts["refine_top_k"], population_size)
        starts = _hybrid.refine_starts(st, k)
        first_best = engine.natural(first, st.best_solution)  # IEHO searched the search box
        num_starts, key = k, jax.random.fold_in(key, 1)
        evaluations = population_size * g1
    else:
        steps, num_starts = num_generations, population_size
        k_starts, key = jax.random.split(key)
        lower, upper = task.search_box
        u = np.asarray(jax.random.uniform(k_starts, (num_starts, task.num_dims), float_dtype()))
        starts = lower[None] + (upper - lower)[None] * u  # uniform, like the metaheuristics
    record.update(opts, smooth_eps=task.smooth_eps)
    plan = engine.plan_gradient(label, tx, task, num_starts, steps, record=record,
                                space=opts["space"])
    state, h, c, r = engine.run_generations(plan, key, starts=starts)
    compile_s, run_s = compile_s + c, run_s + r
    evaluations += opts["grad_cost"] * num_starts * steps

    # Exact re-score at the tuning dt (one fixed noise key): the per-start bests (+ IEHO best).
    cand = engine.natural(plan, state.start_best_solution)
    if first_best is not None:
        cand = np.concatenate([first_best[None], cand])
    exact, c = engine.exact_fitness(cand, task)
    compile_s += c
    evaluations += cand.shape[0]
    i = int(np.argmin(exact))  # ties keep index 0 = the IEHO best in the hybrid
    surrogate = np.minimum.accumulate(np.asarray(h, float))
    if history:
        surrogate = np.minimum(surrogate, history[-1])
    history.extend(surrogate.tolist())
    if progress is not None and callable(progress) and progress is not True:
        progress(num_generations, num_generations, float(exact[i]))
    config_plan = plan._replace(population_size=population_size,
                                num_generations=num_generations)
    info = {"steps": steps,
            "surrogate_best_fitness": float(np.min(np.asarray(state.start_best_fitness))),
            "ieho_phase_fitness": None if first_best is None else float(exact[0])}
    config = tune_config(config_plan, seed, imports, gradient=info)
    return _result(config_plan, seed, cand[i], float(exact[i]), np.asarray(history), compile_s,
                   run_s, t0, evaluations, 1, config)


# ----------------------------------------------------------------------------------------
# Options of gradient tuning (checked before anything compiles)

GRADIENT_HYPERPARAMETERS = ("learning_rate", "space", "smooth_eps", "grad_cost")


def gradient_options(hp: dict, hybrid: bool) -> tuple[dict, dict]:
    """(gradient options, the rest: IEHO hyper-parameters of the hybrid), checked.

    The surrogate width ``smooth_eps`` is a task setting, not an option of the runner.
    """
    hp = dict(hp)
    opts = {
        "learning_rate": check_real("learning_rate", hp.pop("learning_rate",
                                                             _grad.DEFAULT_LEARNING_RATE),
                                    positive=True),
        "space": _grad.check_space(hp.pop("space", "log")),
        "grad_cost": check_real("grad_cost", hp.pop("grad_cost", _grad.GRAD_COST),
                                positive=True),
    }
    if hybrid:
        opts["hybrid_fraction"] = check_real("hybrid_fraction", hp.pop("hybrid_fraction", 0.5))
        opts["refine_top_k"] = check_int("refine_top_k", hp.pop("refine_top_k", 8), 1)
        if not 0.0 < opts["hybrid_fraction"] < 1.0:
            raise ParameterError(f"{{hybrid_fraction}} must be in (0, 1), got "
                                 f"{opts['hybrid_fraction']}", "hybrid_fraction")
    for k in ("learning_rate", "grad_cost"):
        if not np.isfinite(np.asarray(opts[k], float_dtype())):
            raise ParameterError(f"{{{k}}} must be finite in {np.dtype(float_dtype()).name}, "
                                 f"got {opts[k]}", k)
    if not hybrid and hp:
        raise ValueError(f"gradient optimisers have no hyper-parameter {', '.join(sorted(hp))};"
                         f" theirs are {list(GRADIENT_HYPERPARAMETERS)}")
    return opts, hp
