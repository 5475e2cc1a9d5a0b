"""Write metrics.json: metrics of the default one-step Euler loop as ieho_jax computed them
before sampled-data control existed (commit 9c73c5c), read by tests/test_sampled.py.

    git worktree add /tmp/before 9c73c5c --detach
    PYTHONPATH=/tmp/before python tests/data/default_loop/make_metrics.py metrics.json
"""

import json
import sys
import warnings

import numpy as np

import ieho_jax as ij

CASES = {
    "paper_stsm": dict(values=[[23.74, 16.843, 0.0004889], [5.0, 1.0, 0.3]], options={}),
    "realistic_stsm": dict(values=[[23.74, 16.843, 0.0004889]],
                           options=dict(objective="realistic", key=7)),
    "pid_limit_noise": dict(values=[[8.0, 2.0, 0.05]],
                            options=dict(controller="pid", tau_max=5.0, noise=[0.01, 0.02],
                                         key=3)),
    "smc_fig8": dict(values=[[5.0, 0.5, 0.05]],
                     options=dict(controller="smc", scenario="scenario2",
                                  mismatch={"m_c": 1.2})),
}


def main(path):
    warnings.simplefilter("ignore")  # pallas in interpret mode
    out = {}
    for name, case in CASES.items():
        opts = dict(case["options"])
        if "noise" in opts:
            opts["noise"] = tuple(opts["noise"])
        for backend, T in (("xla", 22.0), ("pallas", 2.0)):
            m = ij.evaluate(np.asarray(case["values"]), T=T, backend=backend, **opts)
            metrics = {k: np.asarray(m[k]).tolist()
                       for k in ("fitness", "effort", "max_torque", "peak_error", "final_error")}
            out[f"{name}/{backend}"] = {**case, "T": T, "backend": backend, "metrics": metrics}
    with open(path, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main(sys.argv[1])
