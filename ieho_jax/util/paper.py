"""The paper's published numbers (Oultiligh et al., Tables 3-5; docs/model.md#paper_results), for
tables.

Plain Python data, nothing computed. Algorithm keys are the registry names ("ieho", "eho",
"gwo", "pso"); gains are ``(k1, lam, k2)`` in the order used everywhere in the project.
"""

from __future__ import annotations

# Table 3: population size, generations and hyper-parameters used by every algorithm.
TABLE3 = {
    "ieho": {"population_size": 400, "num_generations": 60, "num_clans": 50,
             "gamma": 1.9, "beta": 0.4, "r0": 2.0},
    "eho": {"population_size": 400, "num_generations": 60, "num_clans": 50,
            "alpha": 0.25, "beta": 0.4},
    "gwo": {"population_size": 400, "num_generations": 60},
    "pso": {"population_size": 400, "num_generations": 60, "w": 0.9, "c1": 0.9, "c2": 1.4},
}

# Table 4: gains found by each algorithm, (k1, lam, k2).
TABLE4 = {
    "ieho": (23.740, 16.843, 4.889e-4),
    "eho": (4.759, 3.791, 0.416),
    "gwo": (4.062, 2.845, 0.0037),
    "pso": (4.719, 2.829, 0.0033),
}

# Table 5: computation time C_T (s, MATLAB/Simulink) and ISE/IAE per scenario and algorithm.
TABLE5 = {
    "scenario1": {
        "ieho": {"c_t": 25.53, "ise_x": 0.4738, "ise_y": 0.0438, "iae_x": 1.1387, "iae_y": 0.3790},
        "eho": {"c_t": 67.28, "ise_x": 0.4983, "ise_y": 0.0578, "iae_x": 1.8224, "iae_y": 0.9699},
        "gwo": {"c_t": 27.63, "ise_x": 0.5343, "ise_y": 0.0869, "iae_x": 2.1743, "iae_y": 1.2380},
        "pso": {"c_t": 51.84, "ise_x": 0.5116, "ise_y": 0.0663, "iae_x": 1.9720, "iae_y": 1.0907},
    },
    "scenario2": {
        "ieho": {"c_t": 26.32, "ise_x": 0.0525, "ise_y": 0.0600, "iae_x": 0.4184, "iae_y": 0.4364},
        "eho": {"c_t": 56.03, "ise_x": 0.0827, "ise_y": 0.0748, "iae_x": 1.1912, "iae_y": 1.0046},
        "gwo": {"c_t": 36.54, "ise_x": 0.1537, "ise_y": 0.1029, "iae_x": 1.7587, "iae_y": 1.3819},
        "pso": {"c_t": 41.83, "ise_x": 0.1230, "ise_y": 0.0829, "iae_x": 1.5889, "iae_y": 1.1588},
    },
}

TABLE5_METRICS = ("c_t", "ise_x", "ise_y", "iae_x", "iae_y")

DISPLAY_NAMES = {"ieho": "IEHO", "eho": "EHO", "gwo": "GWO", "pso": "PSO"}


def display_name(algorithm: str) -> str:
    """'ieho' -> 'IEHO' (unknown names upper-cased)."""
    return DISPLAY_NAMES.get(algorithm, algorithm.upper())
