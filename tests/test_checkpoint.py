"""Checkpoint and resume of tune (bitwise), and tune sharded over forced host devices."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from compile_events import compiles

import ieho_jax
from ieho_jax.tuning import checkpoint as ckpt

SMALL = dict(population_size=8, num_generations=4, T=1.0, dt=0.02, eval_dt=0.02, num_clans=2)


class Stop(Exception):
    pass


def _stop_at(generation):
    def progress(done, total, best):
        if done >= generation:
            raise Stop

    return progress


def test_resumed_equals_uninterrupted(tmp_path):
    whole_path, cut_path = str(tmp_path / "whole.npz"), str(tmp_path / "cut.npz")
    whole = ieho_jax.tune("ieho", seed=3, checkpoint=whole_path, **SMALL)
    with pytest.raises(Stop):
        ieho_jax.tune("ieho", seed=3, checkpoint=cut_path, checkpoint_every=2,
                      progress=_stop_at(3), **SMALL)
    meta, history, _ = ckpt.read(cut_path)
    assert meta["done"] == 2 and history.shape == (2,)  # saved at 2, interrupted after 3
    resumed = ieho_jax.tune("ieho", seed=3, checkpoint=cut_path, checkpoint_every=2, **SMALL)
    assert resumed.history == whole.history
    assert resumed.best_gains == whole.best_gains
    assert resumed.best_fitness == whole.best_fitness
    assert resumed.metrics == whole.metrics
    m1, h1, leaves1 = ckpt.read(whole_path)
    m2, h2, leaves2 = ckpt.read(cut_path)
    assert m1["done"] == m2["done"] == 4 and m1["treedef"] == m2["treedef"]
    assert np.array_equal(h1, h2)
    assert len(leaves1) == len(leaves2) > 2
    for a, b in zip(leaves1, leaves2):
        assert a.dtype == b.dtype and np.array_equal(a, b)  # bitwise: NaN-free state
    # A finished checkpoint returns at once, without running a generation.
    again = ieho_jax.tune("ieho", seed=3, checkpoint=cut_path, **SMALL)
    assert again.history == whole.history and again.run_time_s == 0.0


def test_checkpoint_of_another_run_and_bad_paths(tmp_path):
    path = str(tmp_path / "run.npz")
    ieho_jax.tune("ieho", seed=1, checkpoint=path, **SMALL)
    before = compiles()
    with pytest.raises(ValueError, match="another run.*seed"):
        ieho_jax.tune("ieho", seed=2, checkpoint=path, **SMALL)
    with pytest.raises(ValueError, match="is a file, not a directory"):  # a missing one is made
        ieho_jax.tune("ieho", checkpoint=str(tmp_path / "run.npz" / "x.npz"), **SMALL)
    with pytest.raises(ValueError, match="without checkpoint"):
        ieho_jax.tune("ieho", checkpoint_every=2, **SMALL)
    with pytest.raises(ValueError, match="positive int"):
        ieho_jax.tune("ieho", checkpoint=path, checkpoint_every=0, **SMALL)
    (tmp_path / "junk.npz").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="cannot read checkpoint"):
        ieho_jax.tune("ieho", checkpoint=str(tmp_path / "junk.npz"), **SMALL)
    assert compiles() == before  # every error above came before compiling


SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax, numpy as np
    import ieho_jax
    from ieho_jax.tuning import checkpoint as ckpt
    kw = dict(population_size=8, num_generations=3, T=1.0, dt=0.02, eval_dt=0.02, num_clans=2,
              seed=5)
    out = {"devices": len(jax.devices())}
    for label, devices in (("all", None), ("one", 1)):
        r = ieho_jax.tune("ieho", devices=devices, **kw)
        out[label] = {"n": r.num_devices, "history": r.history, "gains": r.best_gains}
    class Stop(Exception): pass
    def stop(done, total, best):
        if done >= 1: raise Stop
    d = sys.argv[1]
    try:
        ieho_jax.tune("ieho", checkpoint=d + "/cut.npz", progress=stop, **kw)
    except Stop:
        pass
    r = ieho_jax.tune("ieho", checkpoint=d + "/cut.npz", **kw)
    out["resumed"] = {"n": r.num_devices, "history": r.history, "gains": r.best_gains}
    print(json.dumps(out))
    """
)


def test_sharded_tune_equals_unsharded_and_resumes(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True,
                          text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == 4
    assert (out["all"]["n"], out["one"]["n"]) == (4, 1)  # devices=1 limits it to one
    # Same run up to float rounding.
    np.testing.assert_allclose(out["all"]["history"], out["one"]["history"], rtol=1e-5)
    np.testing.assert_allclose(out["all"]["gains"], out["one"]["gains"], rtol=1e-5)
    # Resumed on four devices: bitwise equal to the uninterrupted run on four devices.
    assert out["resumed"] == out["all"]
