"""Every registered optimiser on COCO's 24 noiseless BBOB functions, reported in COCO's terms.

    python benchmarks/bbob.py                  # full: see the defaults below
    python benchmarks/bbob.py --tiny           # smoke test: 2 functions, D = 2, 2 optimisers
    python benchmarks/bbob.py --dims 2 5 --functions 1 8 15 --algorithms pso cmaes
    python benchmarks/bbob.py --algorithms ipop-cmaes evosax-cma_es cmaes --coco-data DIR --cocopp

Setup (COCO's ``bbob`` suite, as ``ieho_jax.problems.bbob`` reproduces it):

* optimisers: every entry of ``ieho_jax.optimizers.OPTIMIZERS`` (picked up at run time) with
  its default hyper-parameters, plus IEHO in its "relative + symmetric" reading
  (``center_mode="relative", r0_mode="symmetric"``), labelled ``ieho-rs``. EHO and IEHO get
  ``num_clans`` = about 8 elephants per clan (Table 3's 400 / 50), the divisor of P nearest
  below ``P // 8`` (P = 40: 5 clans of 8).
* population P = 40 for every optimiser and dimension; a run is ``G = floor(budget D / P)``
  generations, ``G P <= budget D`` evaluations (budget multiplier 1e4: COCO's usual 10^4 D);
* functions f1-f24, D = 2, 5, 10, 20, instances 1-5, one run per instance (``--seeds``: runs per
  instance; COCO's instances are the repetitions), search box [-5, 5]^D (the optimisers
  sample and clip there; COCO's region of interest);
* float64 (``jax.enable_x64`` inside the script): in float32 ``f`` (which includes ``f_opt``,
  up to 1000) cannot resolve ``f - f_opt`` below ~1e-4, and COCO's targets go to 1e-8.

Measured: the best-so-far ``f`` after every generation (the run's history), so the runtime to
a target is ``(g + 1) P`` evaluations for the first generation ``g`` whose best-so-far is within
the target, to one generation's resolution (the optimisers evaluate P points at once).
Targets: COCO's 51, ``f_opt + 10^k``, ``k = 2, 1.8, ..., -8``.

Outputs (``--out``, default ``benchmarks/out/bbob/``):

* ``bbob_ecdf_d<D>.png``: per dimension, the empirical cumulative distribution of runtimes
  (evaluations / D, log axis) over all (function, instance, run, target) of each function
  group and of all functions, one line per optimiser. Unlike ``cocopp`` there are no
  simulated restarts (bootstrapped runtimes beyond a run's budget): a target a run did not reach
  within its budget counts as never reached.
* ``bbob_table.md``: fraction of (function, instance, run, target) reached within 10^2 D,
  10^3 D and 10^4 D evaluations (up to the budget) per optimiser and dimension, and at the full
  budget per function group; ``bbob_summary.json``: the same numbers, per-function fractions,
  the ECDFs and the configuration and times.
* ``raw/<label>_d<D>_f<F>.npz``, one per (optimiser, dimension, function) cell: every run's
  best-so-far history, losslessly (the generations where it improved and its values, ``f`` not
  ``f - f_opt``), ``f_opt``, instances, seeds, P, G and the cell's wall and compile times. A
  rerun skips cells whose file exists with the same configuration (resumable; files are
  written atomically); ``--summary-only`` rebuilds the tables and figures from them.

COCO's own data format for ``cocopp`` (``--coco-data DIR``): a best-so-far history per
generation is not COCO data (COCO's ``.dat`` / ``.tdat`` / ``.info`` records hold the exact
evaluation at which each target was hit, its f-value and solution), so the runs are *replayed*
instead: ``ieho_jax.optimizers.coco.write_coco_data`` reruns each label's runs (the same keys:
the same runs as the cells) and feeds every candidate, in order, to a ``cocoex.Problem`` with
the ``bbob`` observer attached, into ``DIR/<label>`` (``DIR/<label>.json``: its configuration;
a folder written with the same one is skipped). ``--cocopp`` then runs ``cocopp`` on those
folders against ``refalgs/best2009-bbob`` (shipped with cocopp), ECDFs only, and copies its
all-function ECDF per dimension to ``cocopp_ecdf_d<D>.png`` beside ours.

Restart CMA-ES (``ipop-cmaes``, ``bipop-cmaes``, when ``ieho_jax.optimizers.restart`` is
there): no fixed P or G; a run gets ``max_evaluations = budget D`` evaluations with its own
population sizes (``4 + floor(3 ln D)`` first) and stops at ``f_opt + 1e-8`` (COCO's final
target; nothing beyond it counts). Its cells come from the COCO export's runs (into
``--coco-data`` or ``out/coco``), stored at evaluation resolution (the evaluations after every
generation where the best-so-far changed). ``evosax-<name>`` labels run
``from_evosax(<name>)`` (registered on the fly when evosax is installed).

One compilation per (optimiser, dimension): the function id reaches ``lax.switch``
(``make_switch_fitness`` over the functions to run) as a traced scalar and the instances' data
as traced arrays; one call runs all instances x runs of a function (``vmap`` over instances of
``make_run(..., batched=True)``, batched over the runs). Progress lines go to stderr.

Runtime of the full default run (8 optimisers x 24 functions x 4 dimensions, 5 instances,
10^4 D evaluations each: 3840 runs, 3.6e8 evaluations), measured on the project's 2-core CPU
machine under ``nice -n 10`` while other workers' tests shared the cores: 19.3 min wall (runs
15.8 min, 32 compilations 3.1 min, 795 s of CPU user time); per optimiser 1.6-3.0 min. A rerun
with everything stored takes ~10 s. Details and results: RESULTS.md ("BBOB (COCO) benchmark");
``bbob_summary.json`` keeps the per-cell run and compile times (``cells_run_s``,
``cells_compile_s``; ``total_s`` is the last invocation's).
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import io
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.optimizers import OPTIMIZERS, get_optimizer, make_run
from ieho_jax.optimizers import coco as coco_module
from ieho_jax.optimizers import run as run_module
from ieho_jax.optimizers.coco import coco_run_key
from ieho_jax.optimizers.registry import get_factory, register_optimizer, static_option_names
from ieho_jax.problems.bbob import (
    GROUP_TITLES,
    GROUPS,
    LOWER,
    NAMES,
    UPPER,
    BBOBData,
    bbob_data,
    bbob_problem,
    make_switch_fitness,
)
from ieho_jax.util.files import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    clean_temporaries,
    ensure_out_dir,
    save_figure,
)

DEFAULT_DIMS = (2, 5, 10, 20)
DEFAULT_INSTANCES = (1, 2, 3, 4, 5)
DEFAULT_POPULATION = 40
DEFAULT_BUDGET_MULTIPLIER = 1e4
TARGET_EXPONENTS = np.round(np.linspace(2.0, -8.0, 51), 1)  # COCO's 51 targets 10^2 .. 10^-8
TABLE_BUDGETS = (1e2, 1e3, 1e4)  # evaluations / D
RS_LABEL = "ieho-rs"
RS_OPTIONS = {"center_mode": "relative", "r0_mode": "symmetric"}
TINY = dict(dims=[2], functions=[1, 21], instances=[1, 2], algorithms=["pso", "gwo"],
            budget_multiplier=1e3, population=16)


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------
# Optimisers
# --------------------------------------------------------------------------------------------


def restart_names() -> tuple[str, ...]:
    """The restart CMA-ES variants (``ieho_jax.optimizers.restart``), () without them."""
    try:
        from ieho_jax.optimizers.restart import RESTART_ALGORITHMS
    except ImportError:
        return ()
    return tuple(RESTART_ALGORITHMS)


def is_restart(label: str) -> bool:
    return label in restart_names()


def register_evosax(label: str) -> bool:
    """Register ``from_evosax(<name>)`` under ``evosax-<name>`` (case-insensitive) if needed;
    False when ``label`` names no evosax strategy (or evosax is missing)."""
    if label in OPTIMIZERS:
        return True
    if not label.startswith("evosax-"):
        return False
    try:
        from ieho_jax.optimizers.evosax_adapter import available_strategies, from_evosax
        names = {n.lower(): n for n in available_strategies()}
    except ImportError:
        return False
    name = names.get(label[len("evosax-"):])
    if name is None:
        return False
    register_optimizer(label, from_evosax(name), replace=True)
    return True


def variants() -> dict[str, tuple[str, dict]]:
    """label -> (registry name, static options): every registered optimiser, ieho-rs and the
    restart CMA-ES variants (run on max_evaluations = budget D, their own population sizes)."""
    out = {}
    for name in OPTIMIZERS:
        out[name] = (name, {})
        if name == "ieho":
            out[RS_LABEL] = ("ieho", dict(RS_OPTIONS))
    for name in restart_names():
        out[name] = (name, {})
    return out


def clan_options(name: str, population: int) -> dict:
    """``num_clans`` for optimisers that have it: about 8 per clan, a divisor of P."""
    if "num_clans" not in static_option_names(name):
        return {}
    clans = max(1, population // 8)
    while population % clans:
        clans -= 1
    return {"num_clans": clans}


def source_digest(name: str) -> str:
    """Hash of the code a cell's numbers depend on: the factory's module, the optimiser modules
    it imports from, the run protocol and the BBOB functions (a stored cell is reused only
    while this is unchanged)."""
    if is_restart(name):
        from ieho_jax.optimizers import restart
        module = restart
    else:
        module = sys.modules[get_factory(name).__module__]
    used = {module.__name__} | {
        getattr(v, "__module__", None) or "" for v in vars(module).values()}
    files = {inspect.getsourcefile(sys.modules[m]) for m in used
             if m.startswith("ieho_jax.optimizers.")}
    files = files | {run_module.__file__, inspect.getsourcefile(bbob_problem)}
    if is_restart(name):  # run (and replayed) through the COCO export
        files.add(coco_module.__file__)
    files = sorted(files)
    digest = hashlib.sha256()
    for path in files:
        with open(path, "rb") as fh:
            digest.update(fh.read())
    return digest.hexdigest()[:16]


def build_solver(name: str, static: dict, population: int, dimension: int, generations: int,
                 functions):
    """``(jitted solve(keys (I, S), function_id, data (I, ...)) -> best-so-far (I, S, G),
    strategy)``: one compilation for every function of ``functions`` and every instance."""
    static = {**clan_options(name, population), **static}
    strategy = get_optimizer(name, population, dimension, num_generations=generations, **static)
    run = make_run(make_switch_fitness(functions), strategy, batched=True,
                   fitness_takes_data=True)
    params = strategy.default_params
    lower = np.full(dimension, LOWER)
    upper = np.full(dimension, UPPER)

    def solve(keys, function_id, data):
        def one_instance(instance_keys, instance_data):
            carry = run.init(instance_keys, lower, upper, params)
            _, history = run.run_chunk(carry, params, generations, (function_id, instance_data))
            return history

        return jax.vmap(one_instance)(keys, data)

    return jax.jit(solve), strategy


def run_keys(function_id: int, instances, seeds):
    """``(I, S)`` typed keys, the same for every optimiser (common random numbers):
    ``coco_run_key``, also the keys of the COCO export's runs."""
    return jnp.stack([jnp.stack([coco_run_key(function_id, i, s) for s in seeds])
                      for i in instances])


def stacked_data(function_id: int, dimension: int, instances) -> BBOBData:
    datas = [bbob_data(function_id, dimension, i) for i in instances]
    return BBOBData(*(jnp.asarray(np.stack(a)) for a in zip(*datas)))


# --------------------------------------------------------------------------------------------
# Raw results: one NPZ per (optimiser, dimension, function), best-so-far histories losslessly
# --------------------------------------------------------------------------------------------


def cell_path(out: str, label: str, dimension: int, function_id: int) -> str:
    return os.path.join(out, "raw", f"{label}_d{dimension:02d}_f{function_id:02d}.npz")


def encode_history(history: np.ndarray):
    """``(generations where the best-so-far changed, its values)``; index 0 always kept."""
    change = np.flatnonzero(np.concatenate([[True], history[1:] != history[:-1]]))
    return change.astype(np.int32), history[change]


def decode_history(generations: np.ndarray, values: np.ndarray, length: int) -> np.ndarray:
    """Inverse of ``encode_history``: the best-so-far after every generation, ``(length,)``."""
    return values[np.searchsorted(generations, np.arange(length), side="right") - 1]


def save_cell(path: str, meta: dict, histories: np.ndarray, f_opt: np.ndarray) -> None:
    """Histories ``(I, S, G)`` of f (float64) as run-length arrays plus metadata."""
    gens, vals, offsets = [], [], [0]
    for h in histories.reshape(-1, histories.shape[-1]):
        g, v = encode_history(h)
        gens.append(g)
        vals.append(v)
        offsets.append(offsets[-1] + len(g))
    buf = io.BytesIO()
    np.savez_compressed(
        buf, meta=json.dumps(meta), f_opt=f_opt, offsets=np.asarray(offsets, np.int64),
        change_generation=np.concatenate(gens), change_value=np.concatenate(vals),
        shape=np.asarray(histories.shape, np.int64))
    atomic_write_bytes(path, buf.getvalue())


def load_cell(path: str):
    """``(meta, histories (I, S, G) of f, f_opt (I,))`` or None if unreadable; an evaluation
    cell (``save_evaluation_cell``) gives ``(meta, runs [(evaluations, best-so-far)], f_opt)``
    with the values at the generations where the best-so-far changed."""
    try:
        with np.load(path) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("resolution") == "evaluations":  # save_evaluation_cell's
                offsets, evals, vals = z["offsets"], z["change_evaluations"], z["change_value"]
                runs = [(evals[a:b], vals[a:b]) for a, b in zip(offsets[:-1], offsets[1:])]
                return meta, runs, np.asarray(z["f_opt"])
            shape = tuple(int(s) for s in z["shape"])
            offsets, gens, vals = z["offsets"], z["change_generation"], z["change_value"]
            runs = [decode_history(gens[a:b], vals[a:b], shape[-1])
                    for a, b in zip(offsets[:-1], offsets[1:])]
            return meta, np.stack(runs).reshape(shape), np.asarray(z["f_opt"])
    except (OSError, ValueError, KeyError):
        return None


def save_evaluation_cell(path: str, meta: dict, runs, f_opt: np.ndarray) -> None:
    """Cells of runs without a fixed P (the restart CMA-ES): per run (instance-major, then
    seed) the evaluations made after each generation and the best-so-far then, stored at the
    generations where the best-so-far changed (``meta["resolution"] == "evaluations"``)."""
    evals, vals, offsets, final = [], [], [0], []
    for evaluations, history in runs:
        g, v = encode_history(np.asarray(history, np.float64))
        evals.append(np.asarray(evaluations, np.int64)[g])
        vals.append(v)
        offsets.append(offsets[-1] + len(g))
        final.append(int(evaluations[-1]))
    buf = io.BytesIO()
    np.savez_compressed(
        buf, meta=json.dumps({**meta, "resolution": "evaluations"}), f_opt=f_opt,
        offsets=np.asarray(offsets, np.int64), change_evaluations=np.concatenate(evals),
        change_value=np.concatenate(vals), final_evaluations=np.asarray(final, np.int64))
    atomic_write_bytes(path, buf.getvalue())


def evaluation_runtimes(runs, f_opt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(runtimes (runs, targets), final f - f_opt (runs,))`` of an evaluation cell's runs
    (``f_opt`` per run): the evaluations after the first generation within each target."""
    targets = 10.0 ** TARGET_EXPONENTS
    rts = np.full((len(runs), targets.size), np.inf)
    final = np.empty(len(runs))
    for k, ((evaluations, values), fo) in enumerate(zip(runs, f_opt)):
        delta = values - fo
        reached = delta[:, None] <= targets[None, :]
        hit = reached.any(axis=0)
        rts[k, hit] = evaluations[np.argmax(reached, axis=0)[hit]]
        final[k] = delta[-1]
    return rts, final


def cell_config(label, name, static, dimension, function_id, instances, seeds, population,
                generations) -> dict:
    """What a cell's results depend on (a stored cell is reused only if this matches)."""
    return dict(label=label, algorithm=name, options=static, dimension=dimension,
                function=function_id, instances=list(instances), seeds=list(seeds),
                population=population, generations=generations, source=source_digest(name))


# --------------------------------------------------------------------------------------------
# COCO-style post-processing
# --------------------------------------------------------------------------------------------


def runtimes(delta: np.ndarray, population: int) -> np.ndarray:
    """Evaluations to reach each target, ``(runs, targets)``; inf where never reached.

    ``delta`` is ``(runs, G)`` best-so-far ``f - f_opt``.
    """
    targets = 10.0 ** TARGET_EXPONENTS
    reached = delta[:, :, None] <= targets[None, None, :]  # (runs, G, T)
    first = np.argmax(reached, axis=1)  # first generation within each target
    hit = np.any(reached, axis=1)
    return np.where(hit, (first + 1.0) * population, np.inf)


def ecdf(rts: np.ndarray, dimension: int, grid: np.ndarray) -> np.ndarray:
    """Fraction of ``rts`` (any shape) with ``evaluations / D <= grid``."""
    flat = np.sort(rts.ravel() / dimension)
    return np.searchsorted(flat, grid, side="right") / max(flat.size, 1)


def summarise(out: str, labels, dims, functions, instances, seeds, population,
              budget_multiplier) -> dict:
    """Read every cell, build the ECDFs, tables and figures; returns the summary dict."""
    grid = np.logspace(0.0, np.log10(budget_multiplier), 121)  # evaluations / D
    summary = dict(targets=[float(k) for k in TARGET_EXPONENTS], grid=grid.tolist(),
                   population=population, budget_multiplier=budget_multiplier,
                   instances=list(instances), seeds=list(seeds), cells={}, ecdf={}, table={},
                   groups={}, missing=[])
    for d in dims:
        for label in labels:
            by_group = {g: [] for g in GROUPS}
            for f in functions:
                cell = load_cell(cell_path(out, label, d, f))
                if cell is None:
                    summary["missing"].append(f"{label} D={d} f{f}")
                    continue
                meta, hist, f_opt = cell
                if meta.get("resolution") == "evaluations":
                    rts, final = evaluation_runtimes(hist, np.repeat(f_opt, len(meta["seeds"])))
                else:
                    delta = (hist - f_opt[:, None, None]).reshape(-1, hist.shape[-1])
                    rts, final = runtimes(delta, meta["population"]), delta[:, -1]
                group = next(g for g, fs in GROUPS.items() if f in fs)
                by_group[group].append(rts)
                summary["cells"][f"{label}|{d}|{f}"] = dict(
                    fraction={f"{b:g}": float(np.mean(rts <= b * d)) for b in TABLE_BUDGETS},
                    best_delta_median=float(np.median(final)),
                    wall_s=meta.get("wall_s"), compile_s=meta.get("compile_s"))
            rows = {g: np.concatenate(v) for g, v in by_group.items() if v}
            if not rows:
                continue
            every = np.concatenate(list(rows.values()))
            key = f"{label}|{d}"
            summary["ecdf"][key] = {g: ecdf(r, d, grid).tolist() for g, r in rows.items()}
            summary["ecdf"][key]["all"] = ecdf(every, d, grid).tolist()
            summary["table"][key] = {f"{b:g}": float(np.mean(every <= b * d))
                                     for b in TABLE_BUDGETS if b <= budget_multiplier}
            summary["groups"][key] = {g: float(np.mean(r <= budget_multiplier * d))
                                      for g, r in rows.items()}
    return summary


def format_table(summary: dict, labels, dims) -> str:
    budgets = [b for b in TABLE_BUDGETS if b <= summary["budget_multiplier"]]
    lines = [
        "Fraction of (function, instance, run, target) pairs reached within the budget "
        "(COCO's 51 targets f_opt + 10^k, k = 2 ... -8; instances "
        f"{summary['instances']}, runs per instance {len(summary['seeds'])}, "
        f"P = {summary['population']}). Best per dimension in bold.",
        "",
        "| D | optimiser | " + " | ".join(f"{b:.0e} D".replace("+0", "") for b in budgets)
        + " | " + " | ".join(GROUPS) + " |",
        "|---|---|" + "---|" * (len(budgets) + len(GROUPS)),
    ]
    for d in dims:
        keys = [(label, f"{label}|{d}") for label in labels if f"{label}|{d}" in summary["table"]]
        if not keys:
            continue
        best = {b: max(summary["table"][k][f"{b:g}"] for _, k in keys) for b in budgets}
        best_group = {g: max(summary["groups"][k].get(g, 0.0) for _, k in keys) for g in GROUPS}
        for label, key in keys:
            cells = []
            for b in budgets:
                v = summary["table"][key][f"{b:g}"]
                cells.append(f"**{v:.3f}**" if v == best[b] else f"{v:.3f}")
            for g in GROUPS:
                v = summary["groups"][key].get(g)
                text = "" if v is None else (f"**{v:.2f}**" if v == best_group[g] else f"{v:.2f}")
                cells.append(text)
            lines.append(f"| {d} | {label} | " + " | ".join(cells) + " |")
    lines += ["", "Groups (at the full budget): " + "; ".join(
        f"{g} = f{fs[0]}-f{fs[-1]} ({GROUP_TITLES[g]})" for g, fs in GROUPS.items()) + "."]
    if summary["missing"]:
        lines += ["", f"Missing cells: {', '.join(summary['missing'])}."]
    return "\n".join(lines) + "\n"


def plot_ecdfs(out: str, summary: dict, labels, dims) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.log10(np.asarray(summary["grid"]))
    paths = []
    panels = list(GROUPS) + ["all"]
    for d in dims:
        keys = [(label, f"{label}|{d}") for label in labels if f"{label}|{d}" in summary["ecdf"]]
        if not keys:
            continue
        fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), sharex=True, sharey=True)
        for ax, panel in zip(axes.ravel(), panels):
            for i, (label, key) in enumerate(keys):
                y = summary["ecdf"][key].get(panel)
                if y is not None:
                    ax.step(grid, y, where="post", label=label, lw=1.4,
                            color=f"C{i % 10}", ls="-" if i < 10 else "--")
            title = "all functions f1-f24" if panel == "all" else (
                f"{GROUP_TITLES[panel]} (f{GROUPS[panel][0]}-f{GROUPS[panel][-1]})")
            ax.set_title(title, fontsize=9)
            ax.set_ylim(0, 1)
            ax.grid(alpha=0.3)
        for ax in axes[-1]:
            ax.set_xlabel("log10(evaluations / D)")
        for ax in axes[:, 0]:
            ax.set_ylabel("fraction of (function, instance, target)")
        axes[0, 0].legend(fontsize=8, loc="upper left")
        fig.suptitle(f"BBOB, D = {d}: runtime ECDF to the 51 targets 10^[-8..2], "
                     f"P = {summary['population']}, instances {summary['instances']}")
        fig.tight_layout()
        path = os.path.join(out, f"bbob_ecdf_d{d:02d}.png")
        save_figure(fig, path)
        plt.close(fig)
        paths.append(path)
    return paths


# --------------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------------


def coco_config(label, name, static, dims, functions, instances, seeds, population,
                budget_multiplier) -> dict:
    """What a label's COCO folder depends on (written beside it as ``<label>.json``)."""
    return dict(label=label, algorithm=name, options=static, dims=list(dims),
                functions=list(functions), instances=list(instances), seeds=list(seeds),
                population=None if is_restart(name) else population,
                budget_multiplier=budget_multiplier, source=source_digest(name))


def coco_export(coco_root, out, label, dims, functions, instances, seeds, population,
                budget_multiplier, save_cells: bool = False) -> None:
    """Write ``label``'s runs in COCO's format to ``coco_root/<label>`` (unless done with the
    same configuration); with ``save_cells`` also store its cells from those same runs (the
    restart CMA-ES: one run serves both)."""
    name, static = variants()[label]
    config = coco_config(label, name, static, dims, functions, instances, seeds, population,
                         budget_multiplier)
    folder = os.path.join(coco_root, label)
    marker = folder + ".json"
    if os.path.exists(marker):
        with open(marker) as fh:
            stored = json.load(fh)
        if stored.get("complete") and stored.get("config") == config:
            log(f"[bbob] COCO data of {label} already written ({folder})")
            return
        if os.path.isdir(folder):  # our own earlier (partial or other) export: rewrite it
            import shutil

            shutil.rmtree(folder)
    elif os.path.exists(folder):
        raise SystemExit(f"{folder} exists but was not written by this script ({marker} is "
                         "missing): remove it or give another --coco-data folder")
    ensure_out_dir(coco_root)
    atomic_write_json(marker, dict(config=config, complete=False))
    if not is_restart(name):
        static = {**clan_options(name, population), **static}
    per_cell = len(instances) * len(seeds)
    pending: dict = {}
    clock = [time.perf_counter()]

    def progress(run):
        now = time.perf_counter()
        key = (run.dimension, run.function)
        pending.setdefault(key, []).append((run, now - clock[0]))
        clock[0] = now
        if len(pending[key]) < per_cell:
            return
        runs = pending.pop(key)
        f_opt = np.array([r.f_opt for r, _ in runs[::len(seeds)]])
        wall = sum(t for _, t in runs)
        log(f"[bbob] COCO {label} D={run.dimension} f{run.function:02d}: median final "
            f"f - f_opt {np.median([r.best_f - r.f_opt for r, _ in runs]):.2e}, evaluations "
            f"{int(np.median([r.evaluations for r, _ in runs]))} (median), "
            f"{wall:.1f} s with compilation")
        if save_cells:
            cell = cell_config(label, name, static, run.dimension, run.function, instances,
                               seeds, None, None)
            cell.update(max_evaluations=int(budget_multiplier * run.dimension))
            meta = {**cell, "wall_s": wall, "compile_s": None, "coco_folder": folder,
                    "restarts": [len(r.restarts) for r, _ in runs], "dtype": "float64"}
            save_evaluation_cell(
                cell_path(out, label, run.dimension, run.function), meta,
                [(np.cumsum(r.population_sizes), r.history) for r, _ in runs], f_opt)

    coco_module.write_coco_data(
        folder, name if is_restart(name) else get_factory(name), dims, functions, instances,
        budget_multiplier=budget_multiplier,
        population_size=None if is_restart(name) else population, seeds=seeds,
        options=static, label=label, progress=progress,
        algorithm_info=f"ieho_jax {label} {json.dumps(static)}, P = "
                       f"{'own' if is_restart(name) else population}, benchmarks/bbob.py")
    atomic_write_json(marker, dict(config=config, complete=True))


def run_cocopp(coco_root: str, labels, out: str, dims) -> list[str]:
    """``cocopp`` on the COCO folders of ``labels`` against the reference that ships with it
    (``refalgs/best2009-bbob.tar.gz``; offline: its archive look-ups only warn), ECDFs only
    (``--rld-only --no-rld-single-fcts``), PNG; the all-functions ECDF per dimension is copied to
    ``out/cocopp_ecdf_d<D>.png``. Returns those paths."""
    import glob
    import shutil
    import warnings

    import cocopp

    folders = []
    for label in labels:
        folder = os.path.join(coco_root, label)
        if not os.path.exists(folder + ".json"):
            log(f"[bbob] cocopp: no COCO data of {label} in {coco_root} (left out)")
            continue
        with open(folder + ".json") as fh:
            if not json.load(fh).get("complete"):
                log(f"[bbob] cocopp: the COCO data of {label} is incomplete (an interrupted "
                    "export): cocopp sees only the runs written")
        folders.append(folder)
    if not folders:
        raise SystemExit(f"no COCO data in {coco_root}: run with --coco-data first")
    reference = os.path.join(os.path.dirname(cocopp.__file__), "refalgs", "best2009-bbob.tar.gz")
    target = os.path.join(out, "cocopp")
    cocopp.genericsettings.figure_file_formats = ["png"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cocopp.main(["--rld-only", "--no-rld-single-fcts", "--no-interactive", "--no-svg",
                     "-o", target, *folders, reference])
    paths = []
    for d in dims:
        found = sorted(glob.glob(os.path.join(target, "*", f"pprldmany_{d:02d}D_noiselessall.png")),
                       key=os.path.getmtime)
        if found:
            paths.append(os.path.join(out, f"cocopp_ecdf_d{d:02d}.png"))
            shutil.copyfile(found[-1], paths[-1])
    return paths


def restart_cells_done(out, label, dims, functions, instances, seeds,
                       budget_multiplier) -> bool:
    name, static = variants()[label]
    for d in dims:
        for f in functions:
            config = cell_config(label, name, static, d, f, instances, seeds, None, None)
            config.update(max_evaluations=int(budget_multiplier * d))
            stored = load_cell(cell_path(out, label, d, f))
            if stored is None or any(stored[0].get(k) != v for k, v in config.items()):
                return False
    return True


def run_cells(out, labels, dims, functions, instances, seeds, population,
              budget_multiplier, coco_root=None) -> None:
    table = variants()
    for label in [x for x in labels if is_restart(x)]:
        # the restart CMA-ES (max_evaluations = budget D, its own population sizes): its
        # cells come from the COCO export's runs (every candidate replayed through cocoex)
        if restart_cells_done(out, label, dims, functions, instances, seeds,
                              budget_multiplier) and coco_root is None:
            log(f"[bbob] {label}: all cells already done")
            continue
        coco_export(coco_root or os.path.join(out, "coco"), out, label, dims, functions,
                    instances, seeds, population, budget_multiplier, save_cells=True)
    labels = [x for x in labels if not is_restart(x)]
    total = len(labels) * len(dims) * len(functions)
    done = 0
    t_start = time.perf_counter()
    for d in dims:
        generations = int(budget_multiplier * d // population)
        if generations < 1:
            raise ValueError(f"budget {budget_multiplier:g} D = {budget_multiplier * d:g} is "
                             f"less than one generation of P = {population}")
        for label in labels:
            name, static = table[label]
            todo = []
            for f in functions:
                config = cell_config(label, name, static, d, f, instances, seeds, population,
                                     generations)
                stored = load_cell(cell_path(out, label, d, f))
                if stored is not None and all(stored[0].get(k) == v for k, v in config.items()):
                    done += 1
                    continue
                todo.append((f, config))
            if not todo:
                log(f"[bbob] {label} D={d}: all {len(functions)} functions already done")
                continue
            solve, strategy = build_solver(name, static, population, d, generations,
                                           [f for f, _ in todo])
            compiled = None
            for f, config in todo:
                keys = run_keys(f, instances, seeds)
                data = stacked_data(f, d, instances)
                t0 = time.perf_counter()
                if compiled is None:
                    compiled = solve.lower(keys, jnp.asarray(f, jnp.int32), data).compile()
                    compile_s = time.perf_counter() - t0
                    t0 = time.perf_counter()
                else:
                    compile_s = 0.0
                history = np.asarray(compiled(keys, jnp.asarray(f, jnp.int32), data), np.float64)
                wall = time.perf_counter() - t0
                f_opt = np.array([bbob_problem(f, d, i).f_opt for i in instances])
                meta = {**config, "wall_s": wall, "compile_s": compile_s,
                        "options_used": {k: v for k, v in strategy.options.items()},
                        "dtype": str(history.dtype)}
                save_cell(cell_path(out, label, d, f), meta, history, f_opt)
                done += 1
                delta = history[..., -1] - f_opt[:, None]
                elapsed = time.perf_counter() - t_start
                log(f"[bbob] {done}/{total} {label} D={d} f{f:02d} {NAMES[f]}: "
                    f"median final f - f_opt {np.median(delta):.2e}, run {wall:.1f} s"
                    + (f", compile {compile_s:.1f} s" if compile_s else "")
                    + f" (elapsed {elapsed / 60:.1f} min)")


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dims", type=int, nargs="+", help=f"default {list(DEFAULT_DIMS)}")
    parser.add_argument("--functions", type=int, nargs="+", help="default 1 .. 24")
    parser.add_argument("--instances", type=int, nargs="+",
                        help=f"default {list(DEFAULT_INSTANCES)}")
    parser.add_argument("--seeds", type=int, default=1,
                        help="runs per instance (default 1: COCO's instances are the repetitions)")
    parser.add_argument("--budget-multiplier", type=float,
                        help=f"evaluations per run / D (default {DEFAULT_BUDGET_MULTIPLIER:g})")
    parser.add_argument("--algorithms", nargs="+",
                        help=f"labels (default: every registered optimiser and {RS_LABEL})")
    parser.add_argument("--population", type=int, help=f"P (default {DEFAULT_POPULATION})")
    parser.add_argument("--out", default=os.path.join("benchmarks", "out", "bbob"))
    parser.add_argument("--tiny", action="store_true",
                        help="smoke test defaults: f1 and f21, D = 2, instances 1-2, pso and gwo, "
                             "P = 16, 1e3 D evaluations (explicit flags still apply)")
    parser.add_argument("--coco-data", metavar="DIR",
                        help="also write every optimiser's runs in COCO's data format to "
                             "DIR/<label> (replayed through cocoex; for python -m cocopp)")
    parser.add_argument("--cocopp", action="store_true",
                        help="then run cocopp on the --coco-data folders of --algorithms "
                             "against best2009 (ECDFs only, out/cocopp; needs --coco-data)")
    parser.add_argument("--summary-only", action="store_true",
                        help="only rebuild the tables and figures from the stored cells")
    args = parser.parse_args(argv)
    available = variants()
    defaults = dict(dims=list(DEFAULT_DIMS), functions=list(range(1, 25)),
                    instances=list(DEFAULT_INSTANCES), algorithms=list(available),
                    budget_multiplier=DEFAULT_BUDGET_MULTIPLIER, population=DEFAULT_POPULATION)
    if args.tiny:
        defaults.update(TINY)
    for k, v in defaults.items():
        if getattr(args, k) is None:
            setattr(args, k, v)
    for label in args.algorithms:
        if label not in available and register_evosax(label):
            available = variants()
    unknown = [a for a in args.algorithms if a not in available]
    if unknown:
        parser.error(f"unknown optimiser(s) {unknown}; available: {list(available)}")
    bad = [f for f in args.functions if not 1 <= f <= 24]
    if bad or min(args.dims) < 2 or min(args.instances) < 1 or args.seeds < 1:
        parser.error("need functions in 1..24, dims >= 2, instances >= 1 and seeds >= 1")
    if args.population < 2 or args.budget_multiplier <= 0:
        parser.error("need population >= 2 and budget-multiplier > 0")
    if args.cocopp and not args.coco_data:
        parser.error("--cocopp needs --coco-data DIR (where the COCO folders are)")
    if args.coco_data and not set(args.dims) <= set(coco_module.COCO_DIMENSIONS):
        parser.error(f"--coco-data needs COCO's dimensions {list(coco_module.COCO_DIMENSIONS)}")
    return args


def main(argv=None) -> dict:
    args = parse_args(argv)
    out = ensure_out_dir(args.out)
    ensure_out_dir(os.path.join(out, "raw"))
    clean_temporaries(out)
    clean_temporaries(os.path.join(out, "raw"))
    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    with jax.enable_x64(True):
        if not args.summary_only:
            log(f"[bbob] {len(args.algorithms)} optimisers x {len(args.functions)} functions x "
                f"D {args.dims}, instances {args.instances} x {args.seeds} run(s), P = "
                f"{args.population}, budget {args.budget_multiplier:g} D -> {out}")
            coco_root = os.path.abspath(args.coco_data) if args.coco_data else None
            run_cells(out, args.algorithms, args.dims, args.functions, args.instances, seeds,
                      args.population, args.budget_multiplier, coco_root)
            if coco_root is not None:
                for label in args.algorithms:
                    if not is_restart(label):
                        coco_export(coco_root, out, label, args.dims, args.functions,
                                    args.instances, seeds, args.population,
                                    args.budget_multiplier)
                log(f"[bbob] COCO data in {coco_root}: python -m cocopp {coco_root}/<label>")
        summary = summarise(out, args.algorithms, args.dims, args.functions, args.instances,
                            seeds, args.population, args.budget_multiplier)
    cells = summary["cells"].values()
    summary.update(cells_run_s=sum(c["wall_s"] or 0.0 for c in cells),
                   cells_compile_s=sum(c["compile_s"] or 0.0 for c in cells))
    summary.update(algorithms=args.algorithms, dims=args.dims, functions=args.functions,
                   variants={k: list(v) for k, v in variants().items()
                             if k in args.algorithms},
                   device=jax.devices()[0].device_kind, total_s=time.perf_counter() - t0,
                   command=" ".join(["python", "benchmarks/bbob.py"] + list(
                       sys.argv[1:] if argv is None else argv)))
    table = format_table(summary, args.algorithms, args.dims)
    atomic_write_text(os.path.join(out, "bbob_table.md"), table)
    atomic_write_json(os.path.join(out, "bbob_summary.json"), summary)
    figures = plot_ecdfs(out, summary, args.algorithms, args.dims)
    if args.cocopp:
        t1 = time.perf_counter()
        figures += run_cocopp(os.path.abspath(args.coco_data), args.algorithms, out, args.dims)
        log(f"[bbob] cocopp took {time.perf_counter() - t1:.0f} s")
    print(table)
    log(f"[bbob] done in {summary['total_s'] / 60:.1f} min; wrote {out}/bbob_table.md, "
        f"bbob_summary.json, {', '.join(os.path.basename(p) for p in figures)}")
    return summary


if __name__ == "__main__":
    main()
