"""nao-kick's DMP against movement_primitives' DMPWithFinalVelocity (Muelling et al. 2013).

Both use the same transformation system with a quintic moving target. The Rust DMP imitates
B-Human's 2015 kick demonstration; its centres, widths and weights are swapped into
DMPWithFinalVelocity, both are integrated finely, and the trajectories must agree to 0.5 mm.
Skipped when movement_primitives is not installed (pip install movement-primitives).
"""
import json
import math
import os
import subprocess
from pathlib import Path

import pytest

np = pytest.importorskip("numpy")
mp_dmp = pytest.importorskip("movement_primitives.dmp")

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT.parent / "shared" / "reference" / "kicks" / "judy_kick_demo_2015.csv"


def nao_kick():
    exe = os.environ.get("NAO_KICK_BIN", str(ROOT / "target" / "release" / "nao-kick"))
    if not Path(exe).exists():
        pytest.skip(f"{exe} not built (cargo build --release)")
    return exe


def test_rust_dmp_matches_movement_primitives_with_the_same_weights(tmp_path):
    out = tmp_path / "dmp"
    subprocess.run(
        [nao_kick(), "dmp", "imitate", "--demo", str(DEMO), "--integrator", "rk4",
         "--substeps", "50", "--out", str(out)],
        check=True,
    )
    w = json.loads((out / "weights.json").read_text())
    ours = np.loadtxt(out / "rollout.csv", delimiter=",", skiprows=1)
    tau = w["tau_s"]
    dmp = mp_dmp.DMPWithFinalVelocity(
        n_dims=3, execution_time=tau, dt=0.01, n_weights_per_dim=w["settings"]["n_weights"],
        int_dt=1e-4, alpha_y=w["settings"]["alpha_z"], beta_y=w["beta_z"])
    ft = dmp.forcing_term
    ft.alpha_z = w["alpha_s"]
    ft.centers[:] = w["centres"]
    ft.widths[:] = w["widths"]
    ft.weights_[:, :] = np.array(w["weights"])
    dmp.configure(start_y=np.array(w["start"]["y"]), start_yd=np.array(w["start"]["yd"]),
                  start_ydd=np.array(w["start"]["ydd"]), goal_y=np.array(w["goal"]["y"]),
                  goal_yd=np.array(w["goal"]["yd"]), goal_ydd=np.zeros(3))
    T, Y = dmp.open_loop(run_t=tau)
    n = min(len(T), len(ours))
    assert abs(T[n - 1] - ours[n - 1, 0]) < 1e-9
    diff = np.abs(Y[:n] - ours[:n, 1:4]).max()
    print(f"max |Rust − movement_primitives| = {diff:.4f} mm over {n} samples")
    assert diff < 0.5, f"max difference {diff:.3f} mm"
    # the comparison has teeth: without the forcing term the paths differ by centimetres
    ft.weights_[:, :] = 0.0
    _, Y0 = dmp.open_loop(run_t=tau)
    assert np.abs(Y0[:n] - ours[:n, 1:4]).max() > 10.0
