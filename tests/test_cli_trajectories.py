"""`dynamo run` keeps the rollouts it computed as trajectory.npz (the rollout kind is tested in
test_cli.py; here the continuum kind: several systems and a sweep, stacked)."""

import json
import os

import numpy as np

from dynamo.experiments import run_config

CONTINUUM = """
experiment = "continuum"
systems = ["continuum", "continuum_cc"]
[input]
step = [0.0, 0.0, 1e-4, 0.0, 0.0, 0.0]
[rollout]
duration = 0.02
dt = 1e-3
save_every = 5
[output]
snapshots = 2
[sweep]
"params.m" = [1.0, 2.0]
"""


def test_continuum_writes_its_rollouts(tmp_path):
    cfg = tmp_path / "continuum.toml"
    cfg.write_text(CONTINUUM)
    out = run_config(str(cfg), str(tmp_path / "out"), progress=False)
    metrics = json.loads(open(os.path.join(out, "metrics.json")).read())
    with np.load(os.path.join(out, "trajectory.npz")) as d:
        assert set(d.files) == {"t", "q", "qd", "u", "systems"}
        assert d["systems"].tolist() == ["continuum", "continuum_cc"]
        np.testing.assert_allclose(d["t"], np.arange(5) * 5e-3, atol=1e-15)
        for k in ("q", "qd", "u"):
            assert d[k].shape == (2, 2, 5, 6)  # (system, sweep point, time, coordinate)
        np.testing.assert_allclose(d["q"][:, :, 0], [[[0.3, 0.3, 0.3, 0.1, 0.1, 0.1]] * 2] * 2)
        np.testing.assert_array_equal(d["u"][..., 2], 1e-4)  # the step input on d3, always on
        for s, name in enumerate(d["systems"]):
            for p, row in enumerate(metrics["systems"][name]):
                assert d["q"][s, p, -1].tolist() == row["q_final"]
