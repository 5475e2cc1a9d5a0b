"""Population sharding over forced host devices (run in a subprocess: XLA flags are global)."""

import json
import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent(
    """
    import json, os
    import jax, numpy as np
    import ieho_jax
    from ieho_jax.sharding import requested_cpu_devices
    gains = np.array([[23.740, 16.843, 4.889e-4], [4.759, 3.791, 0.416], [4.062, 2.845, 0.0037],
                      [4.719, 2.829, 0.0033], [1.0, 1.0, 0.1], [10.0, 5.0, 0.5]])
    out = {"devices": len(jax.devices()), "requested": requested_cpu_devices()}
    for label, devices in (("all", None), ("one", 1), ("two", 2)):
        m = ieho_jax.evaluate(gains, T=6.0, devices=devices)
        out[label] = np.asarray(m.fitness).tolist()
        out[label + "_effort"] = np.asarray(m.effort).tolist()
    m4 = ieho_jax.evaluate(np.concatenate([gains, gains[:2]]), T=6.0)
    out["sharded_spec"] = str(m4.fitness.sharding.spec)
    try:
        ieho_jax.evaluate(gains, T=6.0, devices=9)
    except ValueError as exc:
        out["error"] = str(exc)
    print(json.dumps(out))
    """
)


def test_sharded_equals_unsharded():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == 4 and out["requested"] == 4
    # Six candidates padded to eight over four devices, against one device: same numbers
    # up to float rounding (different kernels may round the chattering effort differently).
    for label in ("all", "two"):
        for a, b in zip(out[label], out["one"]):
            assert abs(a - b) <= 1e-5 * abs(b)
        for a, b in zip(out[label + "_effort"], out["one_effort"]):
            assert abs(a - b) <= 1e-3 * abs(b)
    assert "pop" in out["sharded_spec"]
    assert "devices=9" in out["error"]
