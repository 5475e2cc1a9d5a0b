"""Files written by ieho_jax 0.2.0 (main at 2c2306e), for tests/data/v0.2."""
import json
import os
import sys

import ieho_jax
from ieho_jax.report.files import open_compare_dir, save_records
from ieho_jax.tuning import prepare_compare, run_compare

out = sys.argv[1]
os.makedirs(out, exist_ok=True)
# 1. a checkpoint of a cmaes run stopped after 2 of 4 generations, and the whole run
call = dict(population_size=8, num_generations=4, seed=5, T=1.0, dt=0.02, eval_dt=0.02,
            objective="realistic", controller="pid", tuned=("Kp", "Ki", "k_x"),
            bounds={"k_x": (0.2, 2.0)}, mismatch={"m_c": 1.1})
whole = ieho_jax.tune("cmaes", **call)
ckpt = os.path.join(out, "checkpoint.npz")

class Stop(Exception):
    pass

def stop_after_two(done, total, best):
    if done >= 2:
        raise Stop

try:
    ieho_jax.tune("cmaes", checkpoint=ckpt, checkpoint_every=1, progress=stop_after_two, **call)
except Stop:
    pass
json.dump({"call": {**call, "tuned": list(call["tuned"]), "bounds": {"k_x": [0.2, 2.0]}},
           "best_gains": list(whole.best_gains), "history": list(whole.history)},
          open(os.path.join(out, "checkpoint_run.json"), "w"), indent=1)
# 2. a tune result (robust objective with model uncertainty, cvar, literal k2 sign)
r = ieho_jax.tune("pso", population_size=8, num_generations=3, seed=2, T=2.0, dt=0.02,
                  eval_dt=0.02, objective="robust", ensemble=2, risk="cvar", cvar_alpha=0.5,
                  heldout=2, literal_k2_sign=True)
json.dump(r.to_dict(), open(os.path.join(out, "tune_robust.json"), "w"), indent=1)
# 3. a sweep file (two algorithms, a grid, robust without uncertainty)
ieho_jax.sweep(os.path.join(out, "sweep.jsonl"), ["pso", "ieho"], {"w": [0.5, 0.7]},
               seeds=2, population_size=8, num_generations=2, T=1.0, dt=0.02, eval_dt=0.02,
               objective="robust", ensemble=2, uncertainty=False,
               hyperparams={"ieho": {"num_clans": 4}})
# 4. a compare directory (smc, noise given)
cmp_dir = os.path.join(out, "compare")
setup = prepare_compare(["gwo", "de"], ["scenario1"], 2, population_size=8, num_generations=2,
                        T=1.0, dt=0.02, eval_dt=0.02, controller="smc", noise=(0.0, 0.01))
open_compare_dir(cmp_dir, setup.config)
run_compare(setup, on_batch=lambda a, rs: save_records(cmp_dir, a, rs))
print("written", os.listdir(out))
