"""The 24 noiseless BBOB functions (COCO's ``bbob`` suite) in JAX, instances as COCO builds them.

``bbob(function_id, dimension, instance)`` gives ``(fitness_fn, f_opt)``: ``fitness_fn`` maps
``(P, D) -> (P,)`` (or ``(D,) -> ()``), pure ``jnp`` and jittable, and reproduces COCO's values
(``cocoex`` 2.8), not the textbook definitions; ``bbob_problem`` adds the optimum ``x_opt``,
the name and the group. Everything an instance needs is drawn once, in NumPy float64, with
COCO's own legacy generator (``bbob2009_unif``: a Park-Miller generator behind a 32-slot
shuffle table, Box-Muller for Gaussians) and COCO's seeds:

* ``rseed = function + 10000 instance``, except f4 (``3 + 10000 instance``, so f3 and f4
  share x_opt) and f18 (``17 + 10000 instance``, shared with f17); ``rot1`` is the rotation of
  seed ``rseed + 1000000`` and ``rot2`` that of seed ``rseed`` (Gram-Schmidt on a Gaussian
  matrix, column by column); ``x_opt = 8 floor(1e4 u) / 1e4 - 4`` from seed ``rseed`` (f12:
  ``rseed + 1000000``), a zero coordinate becoming ``-1e-5``;
* ``f_opt = clip(round(100 * 100 g1 / g2) / 100, -1000, 1000)`` with ``g1``, ``g2`` Gaussians
  of seeds ``r + 10000 instance`` and that ``+ 1``, ``r = function`` (4 -> 3, 18 -> 17).

The transformations are COCO's: ``T_osz``, ``T_asy^beta``, ``Lambda^alpha = diag(alpha^(i /
(2 (D - 1))))``, the boundary penalty ``f_pen = sum max(0, |x_i| - 5)^2`` with each function's
factor, and the special cases: f5's optimum at the corner ``5 sign(x_opt)`` (beyond it the
slope is flat), f8/f9/f19's ``max(1, sqrt(D) / 8)`` scaling and ``+1`` / ``+0.5`` shifts, f20's
``1_+-`` vector and ``z_hat`` coupling, f21/f22's peaks, f23's 32-term sums and f24's two
funnels.

For a compiled run that serves every function and instance through data (as
:func:`ieho_jax.problems.switch_fitness` does for the shifted functions), ``bbob_data`` gives
an instance's arrays (``BBOBData``, the same shapes for every function of a dimension) and
``bbob_switch_fitness(population, (function_id, data))`` picks the function with ``lax.switch``
(``make_switch_fitness(ids)`` over a subset).

In float32 the values carry float32 rounding: ``f - f_opt`` to about 1e-6 relative for most
functions, worse where COCO's definition amplifies it (f16's ``3^11`` frequencies, the
steps of f7); ``f`` itself includes ``f_opt`` (up to 1000), so in float32 ``f - f_opt`` below
about ``|f_opt| 1e-7`` is not resolved: targets down to 1e-8 need float64
(``jax_enable_x64``).

The entry points and the types they return are re-exported by :mod:`ieho_jax.problems`;
``ieho_jax.optimizers.bbob``, where this module lived before, is a deprecated alias of it,
kept for one release.
"""

from __future__ import annotations

import functools
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ieho_jax.util.checks import check_int, float_dtype

#: The number of noiseless BBOB functions (f1-f24).
NUM_FUNCTIONS = 24
#: Gallagher peaks held by BBOBData (f22's 21 padded with zero-height ones).
MAX_PEAKS = 101
#: COCO's region of interest [LOWER, UPPER]^D = [-5, 5]^D.
LOWER, UPPER = -5.0, 5.0

#: Function id -> COCO's name of the function.
NAMES: dict[int, str] = {
    1: "sphere",
    2: "separable ellipsoid",
    3: "separable Rastrigin",
    4: "Bueche-Rastrigin",
    5: "linear slope",
    6: "attractive sector",
    7: "step ellipsoid",
    8: "Rosenbrock",
    9: "rotated Rosenbrock",
    10: "ellipsoid",
    11: "discus",
    12: "bent cigar",
    13: "sharp ridge",
    14: "different powers",
    15: "Rastrigin",
    16: "Weierstrass",
    17: "Schaffer F7",
    18: "ill-conditioned Schaffer F7",
    19: "composite Griewank-Rosenbrock F8F2",
    20: "Schwefel x sin(x)",
    21: "Gallagher 101 peaks",
    22: "Gallagher 21 peaks",
    23: "Katsuura",
    24: "Lunacek bi-Rastrigin",
}

#: COCO's five function groups (as its postprocessing aggregates them).
GROUPS: dict[str, tuple[int, ...]] = {
    "separable": (1, 2, 3, 4, 5),
    "moderate": (6, 7, 8, 9),
    "ill-conditioned": (10, 11, 12, 13, 14),
    "multi-modal": (15, 16, 17, 18, 19),
    "weakly-structured": (20, 21, 22, 23, 24),
}
#: Group name -> its title in tables.
GROUP_TITLES: dict[str, str] = {
    "separable": "separable",
    "moderate": "low or moderate conditioning",
    "ill-conditioned": "high conditioning, unimodal",
    "multi-modal": "multi-modal, adequate global structure",
    "weakly-structured": "multi-modal, weak global structure",
}
#: Function id -> the name of its group.
FUNCTION_GROUPS: dict[int, str] = {f: g for g, fs in GROUPS.items() for f in fs}

__all__ = [
    "BBOBData",
    "BBOBProblem",
    "FUNCTION_GROUPS",
    "GROUPS",
    "GROUP_TITLES",
    "LOWER",
    "MAX_INSTANCE",
    "NAMES",
    "NUM_FUNCTIONS",
    "UPPER",
    "bbob",
    "bbob_data",
    "bbob_problem",
    "bbob_switch_fitness",
    "make_switch_fitness",
]


class BBOBData(NamedTuple):
    """Arrays of one instance (float64 NumPy from ``bbob_data``; any float dtype when traced).

    Shapes depend on the dimension only, so instances of every function stack and pass through
    one compiled ``lax.switch``. A function reads the fields it needs; the others are zeros.
    """

    xopt: np.ndarray  # (D,) COCO's internal shift x_opt (f5: the corner 5 sign(x_opt))
    fopt: np.ndarray  # () f_opt
    rot1: np.ndarray  # (D, D) rotation of seed rseed + 1000000
    rot2: np.ndarray  # (D, D) rotation of seed rseed (f9, f19, f21, f22: their only rotation)
    sign: np.ndarray  # (D,) f20's and f24's vector 1_+-
    peaks: np.ndarray  # (MAX_PEAKS, D) f21/f22: local optima y_i in rotated coordinates
    peak_scales: np.ndarray  # (MAX_PEAKS, D) f21/f22: diagonal of C_i
    peak_values: np.ndarray  # (MAX_PEAKS,) f21/f22: heights w_i (padding: 0)


class BBOBProblem(NamedTuple):
    """One instance of a BBOB function (from ``bbob_problem``): the fitness, COCO's optimum
    ``f_opt`` at ``x_opt``, the ids, name and group, and the instance's ``BBOBData``."""

    fitness_fn: Callable  # (P, D) -> (P,), or (D,) -> ()
    f_opt: float  # COCO's optimal value
    x_opt: np.ndarray  # (D,) COCO's best_parameter (the minimiser; f5: the corner)
    function_id: int
    dimension: int
    instance: int
    name: str
    group: str  # a key of GROUPS
    data: BBOBData  # the instance's arrays (for bbob_switch_fitness)


# --------------------------------------------------------------------------------------------
# COCO's legacy random numbers and instance data (NumPy float64, built once per instance)
# --------------------------------------------------------------------------------------------


def _unif(n: int, seed: int) -> np.ndarray:
    """COCO's ``bbob2009_unif``: ``n`` uniform numbers in (0, 1) from ``seed``."""
    seed = max(abs(int(seed)), 1)
    table = [0] * 32
    for i in range(39, -1, -1):
        tmp = seed // 127773
        seed = 16807 * (seed - tmp * 127773) - 2836 * tmp
        if seed < 0:
            seed += 2147483647
        if i < 32:
            table[i] = seed
    current = table[0]
    out = np.empty(n)
    for i in range(n):
        tmp = seed // 127773
        seed = 16807 * (seed - tmp * 127773) - 2836 * tmp
        if seed < 0:
            seed += 2147483647
        slot = current // 67108865
        current = table[slot]
        table[slot] = seed
        out[i] = current / 2.147483647e9
    out[out == 0.0] = 1e-99
    return out


def _gauss(n: int, seed: int) -> np.ndarray:
    """COCO's ``bbob2009_gauss``: Box-Muller on ``2 n`` uniform numbers."""
    u = _unif(2 * n, seed)
    g = np.sqrt(-2.0 * np.log(u[:n])) * np.cos(2.0 * math.pi * u[n:])
    g[g == 0.0] = 1e-99
    return g


def _rotation(seed: int, d: int) -> np.ndarray:
    """COCO's ``bbob2009_compute_rotation``: Gram-Schmidt on the columns of a Gaussian matrix."""
    b = _gauss(d * d, seed).reshape(d, d).T.copy()  # B[i][j] = g[j d + i]
    for i in range(d):
        for j in range(i):
            b[:, i] -= (b[:, i] @ b[:, j]) * b[:, j]
        b[:, i] /= math.sqrt(b[:, i] @ b[:, i])
    return b


def _xopt(seed: int, d: int) -> np.ndarray:
    """COCO's ``bbob2009_compute_xopt``: on a 1e-4 grid in [-4, 4), no coordinate exactly 0."""
    x = 8.0 * np.floor(1e4 * _unif(d, seed)) / 1e4 - 4.0
    x[x == 0.0] = -1e-5
    return x


# Functions whose instances use another function's seeds (COCO's rseed_3 and rseed_17)
_SEED_FUNCTION = {4: 3, 18: 17}


def _rseed(function_id: int, instance: int) -> int:
    return _SEED_FUNCTION.get(function_id, function_id) + 10000 * instance


def _fopt(function_id: int, instance: int) -> float:
    """COCO's ``bbob2009_compute_fopt``: rounded to 0.01 and clipped to [-1000, 1000]."""
    rseed = _rseed(function_id, instance)
    ratio = _gauss(1, rseed)[0] / _gauss(1, rseed + 1)[0]
    return float(min(1000.0, max(-1000.0, math.floor(100.0 * 100.0 * ratio + 0.5) / 100.0)))


def _gallagher(seed: int, d: int, num_peaks: int):
    """f21/f22's peaks (COCO's ``f_gallagher_bbob_problem_allocate``).

    Returns ``(rotation, x_opt, peaks (num_peaks, D) in rotated coordinates, scales, values)``.
    """
    if num_peaks == 101:  # (COCO's first peak condition sqrt(1000) for f21, 1000 for f22)
        first_condition, b, c = math.sqrt(1000.0), 10.0, 5.0
    else:
        first_condition, b, c = 1000.0, 9.8, 4.9
    rotation = _rotation(seed, d)
    order = np.argsort(_unif(num_peaks - 1, seed), kind="stable")
    conditions = np.concatenate([[first_condition], 1000.0 ** (order / (num_peaks - 2))])
    values = np.concatenate([[10.0], np.arange(num_peaks - 1) / (num_peaks - 2) * 8.0 + 1.1])
    scales = np.empty((num_peaks, d))
    for i in range(num_peaks):
        rank = np.argsort(_unif(d, seed + 1000 * i), kind="stable")
        scales[i] = conditions[i] ** (rank / (d - 1) - 0.5)
    u = _unif(d * num_peaks, seed).reshape(num_peaks, d)
    local = b * u - c  # (peak, coordinate) before the rotation
    local[0] *= 0.8
    x_opt = local[0].copy()
    return rotation, x_opt, local @ rotation.T, scales, values


# Functions with the rotation of seed rseed + 1000000 (rot1) / of seed rseed (rot2)
_USES_ROT1 = frozenset((6, 7, 10, 11, 12, 13, 14, 15, 16, 17, 18, 23, 24))
_USES_ROT2 = frozenset((6, 7, 9, 13, 15, 16, 17, 18, 19, 23, 24))  # (+ f21, f22's own)


@functools.lru_cache(maxsize=512)
def _instance(function_id: int, dimension: int, instance: int) -> tuple[BBOBData, np.ndarray]:
    """``(BBOBData, x_opt)`` of one instance (cached: never mutate, hand out copies)."""
    f, d = function_id, dimension
    rseed = _rseed(f, instance)
    xopt = _xopt(rseed + 1000000 if f == 12 else rseed, d)
    rot1 = _rotation(rseed + 1000000, d) if f in _USES_ROT1 else np.zeros((d, d))
    rot2 = _rotation(rseed, d) if f in _USES_ROT2 else np.zeros((d, d))
    sign = np.zeros(d)
    peaks, peak_scales = np.zeros((MAX_PEAKS, d)), np.zeros((MAX_PEAKS, d))
    peak_values = np.zeros(MAX_PEAKS)
    x_best = None  # COCO's best_parameter where it is not the internal x_opt
    if f == 4:
        xopt[::2] = np.abs(xopt[::2])
    elif f == 5:
        xopt = np.where(xopt < 0.0, LOWER, UPPER)
    elif f == 8:
        xopt = 0.75 * xopt
    elif f in (9, 19):  # not used by the function: its minimiser, z = factor rot2 x + 1/2 = 1
        xopt = rot2.sum(axis=0) / (2.0 * _rosenbrock_factor(d))
    elif f == 20:
        sign = np.where(_unif(d, rseed) < 0.5, -1.0, 1.0)
        xopt = 0.5 * 4.2096874637 * sign
        x_best = 0.5 * 4.2096874633 * sign  # COCO's best_parameter has its own rounding
    elif f in (21, 22):
        n = 101 if f == 21 else 21
        rot2, xopt, peaks[:n], peak_scales[:n], peak_values[:n] = _gallagher(rseed, d, n)
    elif f == 24:
        sign = np.where(_gauss(d, rseed) < 0.0, -1.0, 1.0)
        xopt = 0.5 * _LUNACEK_MU0 * sign
    data = BBOBData(xopt=xopt, fopt=np.asarray(_fopt(f, instance)), rot1=rot1, rot2=rot2,
                    sign=sign, peaks=peaks, peak_scales=peak_scales, peak_values=peak_values)
    return data, (xopt if x_best is None else x_best)


#: The largest instance number accepted. COCO's suites use instances 1-15 (bbob 2009) and
#: others below 1000 in later years. COCO's generator (its seeds are function + 10000 times
#: the instance, an int32) would accept up to 214748, but instances past this limit were never
#: published or checked against COCO here, so they are refused rather than silently made up.
MAX_INSTANCE = 1000


def _check(function_id, dimension, instance) -> tuple[int, int, int]:
    function_id = check_int("function_id", function_id, 1)
    if function_id > NUM_FUNCTIONS:
        raise ValueError(f"function_id must be in 1..{NUM_FUNCTIONS}, got {function_id}")
    dimension = check_int("dimension", dimension, 2)  # COCO's definitions divide by D - 1
    instance = check_int("instance", instance, 1)
    if instance > MAX_INSTANCE:
        raise ValueError(f"instance must be in 1..{MAX_INSTANCE} (COCO's instances; the "
                         f"standard bbob set is 1..15), got {instance}")
    return function_id, dimension, instance


def bbob_data(function_id: int, dimension: int, instance: int = 1) -> BBOBData:
    """The arrays of one instance, float64 NumPy (for ``bbob_switch_fitness``)."""
    data, _ = _instance(*_check(function_id, dimension, instance))
    return BBOBData(*(np.array(a) for a in data))


# --------------------------------------------------------------------------------------------
# Shared transformations (x: (P, D), the dtype of the computation)
# --------------------------------------------------------------------------------------------


def _frac(d: int) -> np.ndarray:
    """``i / (D - 1)`` for ``i = 0 .. D - 1``."""
    return np.arange(d) / (d - 1.0)


def _row(values, like) -> jax.Array:
    """A NumPy ``(D,)`` constant as a ``(1, D)`` row in ``like``'s dtype."""
    return jnp.asarray(values, like.dtype)[None]


def _lambda(alpha: float, d: int) -> np.ndarray:
    """Diagonal of ``Lambda^alpha``: ``alpha^(i / (2 (D - 1)))``."""
    return alpha ** (0.5 * _frac(d))


def _rotate(matrix, y):
    """``matrix @ y`` for every row of ``y`` (full precision on every backend)."""
    return jnp.matmul(y, matrix.T, precision=jax.lax.Precision.HIGHEST)


def _shift(x, xopt):
    return x - xopt[None]


def t_osz(x):
    """COCO's oscillation ``T_osz`` (elementwise; 0 stays 0)."""
    nonzero = x != 0
    t = 10.0 * jnp.log(jnp.where(nonzero, jnp.abs(x), 1.0))  # log|x| / 0.1
    wiggle = jnp.where(x > 0, jnp.sin(t) + jnp.sin(0.79 * t),
                       jnp.sin(0.55 * t) + jnp.sin(0.31 * t))
    # COCO: sign(x) exp(t + 0.49 wiggle)^0.1 (written without the overflowing exp)
    return jnp.where(nonzero, jnp.sign(x) * jnp.exp(0.1 * (t + 0.49 * wiggle)), 0.0)


def t_asy(x, beta: float):
    """COCO's ``T_asy^beta``: ``x^(1 + beta i / (D - 1) sqrt(x))`` where ``x > 0``."""
    positive = x > 0
    base = jnp.where(positive, x, 1.0)
    exponent = 1.0 + beta * _row(_frac(x.shape[-1]), x) * jnp.sqrt(base)
    return jnp.where(positive, base**exponent, x)


def f_pen(x):
    """``sum max(0, |x_i| - 5)^2``: the distance to [-5, 5]^D squared."""
    return jnp.sum(jnp.maximum(jnp.abs(x) - UPPER, 0.0) ** 2, axis=-1)


def _rastrigin(z):
    d = z.shape[-1]
    return 10.0 * (d - jnp.sum(jnp.cos(2.0 * jnp.pi * z), axis=-1)) + jnp.sum(z**2, axis=-1)


def _ellipsoid(z):
    return jnp.sum(_row(1e6 ** _frac(z.shape[-1]), z) * z**2, axis=-1)


def _rosenbrock(z):
    return (100.0 * jnp.sum((z[:, :-1] ** 2 - z[:, 1:]) ** 2, axis=-1)
            + jnp.sum((z[:, :-1] - 1.0) ** 2, axis=-1))


def _rosenbrock_factor(d: int) -> float:
    return max(1.0, math.sqrt(d) / 8.0)


def _mixed(d: BBOBData, alpha: float, y):
    """``rot1 Lambda^alpha rot2 y`` (COCO's matrix ``M`` of f6, f13, f15, f16, f23)."""
    return _rotate(d.rot1, _row(_lambda(alpha, y.shape[-1]), y) * _rotate(d.rot2, y))


# --------------------------------------------------------------------------------------------
# The 24 functions: (P, D), BBOBData -> (P,)
# --------------------------------------------------------------------------------------------


def f1_sphere(x, d: BBOBData):
    """``||x - x_opt||^2``."""
    return jnp.sum(_shift(x, d.xopt) ** 2, axis=-1) + d.fopt


def f2_ellipsoid(x, d: BBOBData):
    """Separable ellipsoid, condition 1e6, of ``T_osz(x - x_opt)``."""
    return _ellipsoid(t_osz(_shift(x, d.xopt))) + d.fopt


def f3_rastrigin(x, d: BBOBData):
    """Separable Rastrigin of ``Lambda^10 T_asy^0.2(T_osz(x - x_opt))``."""
    z = _row(_lambda(10.0, x.shape[-1]), x) * t_asy(t_osz(_shift(x, d.xopt)), 0.2)
    return _rastrigin(z) + d.fopt


def f4_bueche_rastrigin(x, d: BBOBData):
    """Rastrigin of ``s_i T_osz(x - x_opt)``: ``s_i = 10^(i / (2 (D - 1)))``, times 10 for even
    (0-based) ``i`` where the argument is positive; ``+ 100 f_pen``."""
    y = t_osz(_shift(x, d.xopt))
    even = jnp.asarray(np.arange(x.shape[-1]) % 2 == 0)[None]
    s = _row(_lambda(10.0, x.shape[-1]), y) * jnp.where((y > 0) & even, 10.0, 1.0)
    return _rastrigin(s * y) + 100.0 * f_pen(x) + d.fopt


def f5_linear_slope(x, d: BBOBData):
    """``sum 5 |s_i| - s_i x_i``, ``s_i = sign(x_opt_i) 10^(i / (D - 1))``; flat beyond the
    optimum ``x_opt = 5 sign`` (COCO: where ``x_i x_opt_i >= 25``, ``x_i`` is taken as
    ``x_opt_i``)."""
    s = jnp.sign(d.xopt)[None] * _row(10.0 ** _frac(x.shape[-1]), x)
    xopt = d.xopt[None]
    z = jnp.where(x * xopt < 25.0, x, xopt)
    return jnp.sum(5.0 * jnp.abs(s) - s * z, axis=-1) + d.fopt


def f6_attractive_sector(x, d: BBOBData):
    """``T_osz(sum (100 z_i)^2 where z_i x_opt_i > 0, else z_i^2)^0.9``,
    ``z = rot1 Lambda^10 rot2 (x - x_opt)``."""
    z = _mixed(d, 10.0, _shift(x, d.xopt))
    weights = jnp.where(z * d.xopt[None] > 0, 1e4, 1.0)
    return t_osz(jnp.sum(weights * z**2, axis=-1)) ** 0.9 + d.fopt


def f7_step_ellipsoid(x, d: BBOBData):
    """``0.1 max(|z_hat_1| / 1e4, sum 100^(i / (D - 1)) z_i^2) + f_pen``: ``z_hat = Lambda^10
    rot2 (x - x_opt)`` rounded (to integers where ``|z_hat| > 0.5``, else to 0.1), ``z = rot1
    z_tilde``."""
    dim = x.shape[-1]
    z_hat = _row(_lambda(10.0, dim), x) * _rotate(d.rot2, _shift(x, d.xopt))
    z_tilde = jnp.where(jnp.abs(z_hat) > 0.5, jnp.floor(z_hat + 0.5),
                        jnp.floor(10.0 * z_hat + 0.5) / 10.0)
    z = _rotate(d.rot1, z_tilde)
    core = jnp.sum(_row(100.0 ** _frac(dim), z) * z**2, axis=-1)
    return 0.1 * jnp.maximum(1e-4 * jnp.abs(z_hat[:, 0]), core) + f_pen(x) + d.fopt


def f8_rosenbrock(x, d: BBOBData):
    """Rosenbrock of ``max(1, sqrt(D) / 8) (x - x_opt) + 1`` (``x_opt`` 0.75 times the usual)."""
    z = _rosenbrock_factor(x.shape[-1]) * _shift(x, d.xopt) + 1.0
    return _rosenbrock(z) + d.fopt


def f9_rosenbrock_rotated(x, d: BBOBData):
    """Rosenbrock of ``max(1, sqrt(D) / 8) rot2 x + 1/2``."""
    z = _rosenbrock_factor(x.shape[-1]) * _rotate(d.rot2, x) + 0.5
    return _rosenbrock(z) + d.fopt


def f10_ellipsoid_rotated(x, d: BBOBData):
    """Ellipsoid, condition 1e6, of ``T_osz(rot1 (x - x_opt))``."""
    return _ellipsoid(t_osz(_rotate(d.rot1, _shift(x, d.xopt)))) + d.fopt


def f11_discus(x, d: BBOBData):
    """``1e6 z_1^2 + sum_{i>1} z_i^2``, ``z = T_osz(rot1 (x - x_opt))``."""
    z = t_osz(_rotate(d.rot1, _shift(x, d.xopt)))
    return 1e6 * z[:, 0] ** 2 + jnp.sum(z[:, 1:] ** 2, axis=-1) + d.fopt


def f12_bent_cigar(x, d: BBOBData):
    """``z_1^2 + 1e6 sum_{i>1} z_i^2``, ``z = rot1 T_asy^0.5(rot1 (x - x_opt))``."""
    z = _rotate(d.rot1, t_asy(_rotate(d.rot1, _shift(x, d.xopt)), 0.5))
    return z[:, 0] ** 2 + 1e6 * jnp.sum(z[:, 1:] ** 2, axis=-1) + d.fopt


def f13_sharp_ridge(x, d: BBOBData):
    """``z_1^2 + 100 sqrt(sum_{i>1} z_i^2)``, ``z = rot1 Lambda^10 rot2 (x - x_opt)``."""
    z = _mixed(d, 10.0, _shift(x, d.xopt))
    return z[:, 0] ** 2 + 100.0 * jnp.sqrt(jnp.sum(z[:, 1:] ** 2, axis=-1)) + d.fopt


def f14_different_powers(x, d: BBOBData):
    """``sqrt(sum |z_i|^(2 + 4 i / (D - 1)))``, ``z = rot1 (x - x_opt)``."""
    z = _rotate(d.rot1, _shift(x, d.xopt))
    exponent = _row(2.0 + 4.0 * _frac(x.shape[-1]), z)
    return jnp.sqrt(jnp.sum(jnp.abs(z) ** exponent, axis=-1)) + d.fopt


def f15_rastrigin_rotated(x, d: BBOBData):
    """Rastrigin of ``rot1 Lambda^10 rot2 T_asy^0.2(T_osz(rot1 (x - x_opt)))``."""
    y = t_asy(t_osz(_rotate(d.rot1, _shift(x, d.xopt))), 0.2)
    return _rastrigin(_mixed(d, 10.0, y)) + d.fopt


_WEIERSTRASS_K = np.arange(12)
_WEIERSTRASS_A, _WEIERSTRASS_B = 0.5**_WEIERSTRASS_K, 3.0**_WEIERSTRASS_K
_WEIERSTRASS_F0 = float(np.sum(_WEIERSTRASS_A * np.cos(2.0 * math.pi * _WEIERSTRASS_B * 0.5)))


def f16_weierstrass(x, d: BBOBData):
    """``10 (1/D sum_i sum_k 2^-k cos(2 pi 3^k (z_i + 1/2)) - f0)^3 + 10/D f_pen``,
    ``z = rot1 Lambda^(1/100) rot2 T_osz(rot1 (x - x_opt))``."""
    z = _mixed(d, 0.01, t_osz(_rotate(d.rot1, _shift(x, d.xopt))))
    a = jnp.asarray(_WEIERSTRASS_A, x.dtype)[None, None]
    b = jnp.asarray(_WEIERSTRASS_B, x.dtype)[None, None]
    total = jnp.sum(a * jnp.cos(2.0 * jnp.pi * (z[..., None] + 0.5) * b), axis=(-2, -1))
    dim = x.shape[-1]
    return 10.0 * (total / dim - _WEIERSTRASS_F0) ** 3 + 10.0 / dim * f_pen(x) + d.fopt


def _schaffers(x, d: BBOBData, condition: float):
    """Schaffer's F7 of ``Lambda^condition rot2 T_asy^0.5(rot1 (x - x_opt))``; ``+ 10 f_pen``."""
    y = _rotate(d.rot2, t_asy(_rotate(d.rot1, _shift(x, d.xopt)), 0.5))
    z = _row(_lambda(condition, x.shape[-1]), y) * y
    s = z[:, :-1] ** 2 + z[:, 1:] ** 2
    core = jnp.mean(s**0.25 * (1.0 + jnp.sin(50.0 * s**0.1) ** 2), axis=-1) ** 2
    return core + 10.0 * f_pen(x) + d.fopt


def f17_schaffers(x, d: BBOBData):
    """Schaffer's F7, condition 10."""
    return _schaffers(x, d, 10.0)


def f18_schaffers_ill_conditioned(x, d: BBOBData):
    """Schaffer's F7, condition 1000 (instances shared with f17's seeds)."""
    return _schaffers(x, d, 1000.0)


def f19_griewank_rosenbrock(x, d: BBOBData):
    """``10 + 10/(D - 1) sum (s_i / 4000 - cos s_i)``, ``s_i`` Rosenbrock's terms of
    ``z = max(1, sqrt(D) / 8) rot2 x + 1/2``."""
    z = _rosenbrock_factor(x.shape[-1]) * _rotate(d.rot2, x) + 0.5
    s = 100.0 * (z[:, :-1] ** 2 - z[:, 1:]) ** 2 + (1.0 - z[:, :-1]) ** 2
    return 10.0 + 10.0 * jnp.mean(s / 4000.0 - jnp.cos(s), axis=-1) + d.fopt


def f20_schwefel(x, d: BBOBData):
    """``0.01 (418.98... - 1/D sum z_i sin sqrt|z_i| + sum max(0, |z_i| - 500)^2)``: ``x_hat =
    2 sign x``, ``z_hat_i = x_hat_i + 0.25 (x_hat_{i-1} - 2 |x_opt_{i-1}|)``, ``z = 100
    (Lambda^10 (z_hat - 2 |x_opt|) + 2 |x_opt|)``."""
    two_abs = 2.0 * jnp.abs(d.xopt)[None]
    x_hat = 2.0 * d.sign[None] * x
    z_hat = jnp.concatenate(
        [x_hat[:, :1], x_hat[:, 1:] + 0.25 * (x_hat[:, :-1] - two_abs[:, :-1])], axis=-1)
    z = 100.0 * (_row(_lambda(10.0, x.shape[-1]), x) * (z_hat - two_abs) + two_abs)
    penalty = jnp.sum(jnp.maximum(jnp.abs(z) - 500.0, 0.0) ** 2, axis=-1)
    core = 418.9828872724339 - jnp.mean(z * jnp.sin(jnp.sqrt(jnp.abs(z))), axis=-1)
    return 0.01 * (penalty + core) + d.fopt


def _gallagher_f(x, d: BBOBData, num_peaks: int):
    """``T_osz(10 - max_i w_i exp(-1/(2D) (z - y_i)^T C_i (z - y_i)))^2 + f_pen``, ``z = rot2 x``
    (``max`` over 0 and the peaks)."""
    z = _rotate(d.rot2, x)
    diff = z[:, None, :] - d.peaks[None, :num_peaks]
    quad = jnp.sum(d.peak_scales[None, :num_peaks] * diff**2, axis=-1)
    heights = d.peak_values[None, :num_peaks] * jnp.exp(-0.5 / x.shape[-1] * quad)
    top = 10.0 - jnp.maximum(jnp.max(heights, axis=-1), 0.0)
    return t_osz(top) ** 2 + f_pen(x) + d.fopt


def f21_gallagher_101(x, d: BBOBData):
    """Gallagher's Gaussian 101-me peaks."""
    return _gallagher_f(x, d, 101)


def f22_gallagher_21(x, d: BBOBData):
    """Gallagher's Gaussian 21-hi peaks."""
    return _gallagher_f(x, d, 21)


_KATSUURA_POW2 = 2.0 ** np.arange(1, 33)


def f23_katsuura(x, d: BBOBData):
    """``10/D^2 (prod_i (1 + i sum_{j=1}^{32} |2^j z_i - round(2^j z_i)| / 2^j)^(10/D^1.2) - 1)
    + f_pen``, ``z = rot1 Lambda^100 rot2 (x - x_opt)``."""
    dim = x.shape[-1]
    z = _mixed(d, 100.0, _shift(x, d.xopt))
    p = jnp.asarray(_KATSUURA_POW2, x.dtype)[None, None]
    t = p * z[..., None]
    # |t - round(t)| is the same for COCO's floor(t + 1/2) and round-half-even (at .5 both
    # give 1/2), and rint stays exact for float32 integers beyond 2^23
    s = jnp.sum(jnp.abs(t - jnp.round(t)) / p, axis=-1)
    prod = jnp.prod(1.0 + _row(np.arange(1, dim + 1), s) * s, axis=-1)
    return 10.0 / dim**2 * (prod ** (10.0 / dim**1.2) - 1.0) + f_pen(x) + d.fopt


_LUNACEK_MU0 = 2.5


def f24_lunacek_bi_rastrigin(x, d: BBOBData):
    """``min(sum (x_hat - mu0)^2, D + s sum (x_hat - mu1)^2) + 10 (D - sum cos 2 pi z_i)
    + 1e4 f_pen``: ``x_hat = 2 sign x``, ``z = rot1 Lambda^100 rot2 (x_hat - mu0)``."""
    dim = x.shape[-1]
    s = 1.0 - 0.5 / (math.sqrt(dim + 20.0) - 4.1)
    mu1 = -math.sqrt((_LUNACEK_MU0**2 - 1.0) / s)
    x_hat = 2.0 * d.sign[None] * x
    z = _mixed(d, 100.0, x_hat - _LUNACEK_MU0)
    funnels = jnp.minimum(jnp.sum((x_hat - _LUNACEK_MU0) ** 2, axis=-1),
                          dim + s * jnp.sum((x_hat - mu1) ** 2, axis=-1))
    ripples = 10.0 * (dim - jnp.sum(jnp.cos(2.0 * jnp.pi * z), axis=-1))
    return funnels + ripples + 1e4 * f_pen(x) + d.fopt


FUNCTIONS: dict[int, Callable] = {
    1: f1_sphere,
    2: f2_ellipsoid,
    3: f3_rastrigin,
    4: f4_bueche_rastrigin,
    5: f5_linear_slope,
    6: f6_attractive_sector,
    7: f7_step_ellipsoid,
    8: f8_rosenbrock,
    9: f9_rosenbrock_rotated,
    10: f10_ellipsoid_rotated,
    11: f11_discus,
    12: f12_bent_cigar,
    13: f13_sharp_ridge,
    14: f14_different_powers,
    15: f15_rastrigin_rotated,
    16: f16_weierstrass,
    17: f17_schaffers,
    18: f18_schaffers_ill_conditioned,
    19: f19_griewank_rosenbrock,
    20: f20_schwefel,
    21: f21_gallagher_101,
    22: f22_gallagher_21,
    23: f23_katsuura,
    24: f24_lunacek_bi_rastrigin,
}


# --------------------------------------------------------------------------------------------
# Public entry points
# --------------------------------------------------------------------------------------------


def _as_population(x, dimension: int):
    """``(P, D)`` float array (a float32/float64 input keeps its dtype) and whether x was 1-D."""
    x = jnp.asarray(x)
    if x.dtype not in (jnp.float32, jnp.float64):
        x = x.astype(float_dtype())
    if x.ndim not in (1, 2) or x.shape[-1] != dimension:
        raise ValueError(f"expected a point ({dimension},) or a population (P, {dimension}), "
                         f"got shape {x.shape}")
    return (x[None], True) if x.ndim == 1 else (x, False)


def _cast(data: BBOBData, dtype) -> BBOBData:
    return BBOBData(*(jnp.asarray(a, dtype) for a in data))


def bbob_problem(function_id: int, dimension: int, instance: int = 1) -> BBOBProblem:
    """COCO's ``bbob`` problem ``f<function_id>``, instance ``instance``, in ``dimension`` D.

    Args:
      function_id: 1..24.
      dimension: D >= 2 (COCO's suite has 2, 3, 5, 10, 20, 40; any D >= 2 works).
      instance: >= 1 (COCO's instance number: the seeds of x_opt, f_opt and the rotations).

    Returns:
      ``BBOBProblem``: ``fitness_fn`` ``(P, D) -> (P,)`` (or ``(D,) -> ()``), pure ``jnp``
      and jittable, computing in the input's float dtype (float32 or float64; other inputs in
      the default float dtype); ``f_opt``; ``x_opt`` (COCO's ``best_parameter``, where
      ``fitness_fn(x_opt) = f_opt``); name, group and the instance's ``data``.
    """
    function_id, dimension, instance = _check(function_id, dimension, instance)
    data, x_opt = _instance(function_id, dimension, instance)
    evaluate = FUNCTIONS[function_id]

    def fitness_fn(x):
        population, single = _as_population(x, dimension)
        values = evaluate(population, _cast(data, population.dtype))
        return values[0] if single else values

    fitness_fn.__name__ = f"bbob_f{function_id}_i{instance}_d{dimension}"
    fitness_fn.__doc__ = (f"BBOB f{function_id} ({NAMES[function_id]}), instance {instance}, "
                          f"D = {dimension}: (P, D) -> (P,).")
    return BBOBProblem(
        fitness_fn=fitness_fn,
        f_opt=float(data.fopt),
        x_opt=np.array(x_opt),
        function_id=function_id,
        dimension=dimension,
        instance=instance,
        name=NAMES[function_id],
        group=FUNCTION_GROUPS[function_id],
        data=BBOBData(*(np.array(a) for a in data)),
    )


def bbob(function_id: int, dimension: int, instance: int = 1) -> tuple[Callable, float]:
    """``(fitness_fn, f_opt)`` of COCO's ``bbob`` function ``function_id`` (see
    :func:`bbob_problem`)."""
    problem = bbob_problem(function_id, dimension, instance)
    return problem.fitness_fn, problem.f_opt


def make_switch_fitness(function_ids=tuple(range(1, NUM_FUNCTIONS + 1))) -> Callable:
    """``fitness_fn(population, (function_id, BBOBData))`` choosing among ``function_ids``.

    ``function_id`` (a BBOB id, one of ``function_ids``; others give one of them, unspecified)
    and the ``BBOBData`` arrays (from ``bbob_data``, cast to the population's dtype) may be
    traced, so one compilation of a ``make_run(..., fitness_takes_data=True)`` serves every
    listed function and every instance of a dimension; fewer functions compile faster. Keep
    ``function_id`` unbatched under ``vmap`` (``lax.switch`` with a batched index evaluates
    every branch).
    """
    ids = [_check(f, 2, 1)[0] for f in function_ids]
    if not ids or len(set(ids)) != len(ids):
        raise ValueError(f"function_ids must be distinct ids in 1..{NUM_FUNCTIONS}, got {ids}")
    branches = [FUNCTIONS[f] for f in ids]
    lookup = np.zeros(NUM_FUNCTIONS + 1, np.int32)
    lookup[ids] = np.arange(len(ids))

    def switch_fitness(population, data):
        function_id, instance_data = data
        index = jnp.asarray(lookup)[jnp.asarray(function_id, jnp.int32)]
        return jax.lax.switch(index, branches, population, instance_data)

    return switch_fitness


bbob_switch_fitness = make_switch_fitness()
bbob_switch_fitness.__doc__ = """``fitness_fn(population, (function_id, BBOBData))`` over all 24
functions (see :func:`make_switch_fitness`)."""
