"""Training sharded over two (CPU host) devices gives the one-device result."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_two_device_sharded_training_equals_one_device():
    # the suite's compile-light flags (conftest), plus two host devices
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2".strip()
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "helpers" / "sharded_run.py")], env=env,
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["devices"] == 2
    for how in ("seeds", "envs"):
        assert out[how]["sharded_log"] == [f"sharding over 2 devices by {how}"], out[how]
        assert out[how]["max_param_diff"] < 1e-4, out[how]
        assert out[how]["returns_equal"], out[how]
