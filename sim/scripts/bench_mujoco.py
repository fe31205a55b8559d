#!/usr/bin/env python3
"""Side-by-side speed of nao-kick's kick episode and the same episode in MuJoCo.

Both engines run this project's configs/robot/nao_v5.urdf: MuJoCo's URDF compiler reads its
primitive collision shapes; the script adds what a URDF cannot say, with this project's values
from configs/world.toml: position servos (legs kp 80 N·m/rad, kd 1; arms and head kp 50, kd 0.3;
force limit 3 × URDF effort), 0.002 kg·m² armature per hinge, the HipYawPitch coupling, a floor,
and the 65 mm / 55 g ball in front of the kick foot. Collisions: soles with floor and ball, ball
with floor (as in ../shared/anchors/mujoco_nao).

The episode is nao-kick's nominal kick (`nao-kick kick --dmp`: the imitated DMP kick plus the
ball's roll to rest), replayed in MuJoCo as its 100 Hz joint commands (open loop, dt 2 ms,
Newton, implicitfast) for the same simulated duration. MuJoCo's episodes run in its native
`rollout` loop; 2 cores = `rollout` with two MjData (two threads).

    pip install mujoco numpy
    cargo build --release
    python sim/scripts/bench_mujoco.py [--nao-kick target/release/nao-kick] [--episodes 24] [--json]

Prints steps/s and episodes/s on 1 and 2 cores for both, and their ratio. MuJoCo is optional:
without it only nao-kick's side is measured.
"""

import argparse
import csv
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
URDF = os.path.join(ROOT, "configs", "robot", "nao_v5.urdf")

LEG = ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")
STAND = {  # configs/world.toml [robot.stand_pose_rad]
    "LHipPitch": -0.4, "RHipPitch": -0.4, "LKneePitch": 0.8, "RKneePitch": 0.8,
    "LAnklePitch": -0.4, "RAnklePitch": -0.4, "LShoulderPitch": 1.5, "RShoulderPitch": 1.5,
    "LShoulderRoll": 0.15, "RShoulderRoll": -0.15, "LElbowYaw": -1.2, "RElbowYaw": 1.2,
    "LElbowRoll": -0.3, "RElbowRoll": 0.3,
}


def nao_kick_side(exe, episodes, robot):
    """The kick episode's commands and nao-kick's own throughput (`bench --json`)."""
    out = tempfile.mkdtemp(prefix="bench_mujoco_")
    subprocess.run([exe, "--robot", robot, "kick", "--dmp", "--trials", "1", "--out", out],
                   check=True, stdout=subprocess.DEVNULL)
    with open(os.path.join(out, "trace.csv")) as f:
        rows = list(csv.DictReader(f))
    js = json.loads(subprocess.run([exe, "--robot", robot, "bench", "--json", "--repeats", "3"], check=True,
                                   capture_output=True, text=True).stdout)
    return rows, js


def mujoco_model(mujoco, rows, robot="legs"):
    text = open(URDF).read()
    # a floating root so that the torso is a free body
    text = text.replace('<link name="torso">',
                        '<link name="base"/>\n  <joint name="root" type="floating">'
                        '<parent link="base"/><child link="torso"/></joint>\n  <link name="torso">', 1)
    efforts = {m.group(1): float(m.group(2)) for m in re.finditer(
        r'<joint name="(\w+)" type="revolute">.*?<limit[^>]*effort="([0-9.]+)"', text, re.S)}
    spec = mujoco.MjSpec.from_string(text)
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    for g in spec.geoms:
        g.contype, g.conaffinity = 0, 0
    for b in spec.bodies:
        if b.name in ("l_ankle", "r_ankle"):
            for g in b.geoms:
                g.contype, g.conaffinity, g.friction = 1, 0, [1.0, 0.005, 0.0001]
    floor = spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    floor.contype, floor.conaffinity, floor.friction = 1, 1, [0.8, 0.005, 0.0001]
    bx, by, bz = (float(rows[0][k]) for k in ("ball_x", "ball_y", "ball_z"))
    ball = spec.worldbody.add_body(name="ball", pos=[bx, by, bz])
    ball.add_freejoint()
    bg = ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.0325, 0, 0], mass=0.055)
    bg.contype, bg.conaffinity = 1, 1
    hinges = []
    if robot == "legs":
        # as nao-kick's default model: arms and head welded to the torso in the stand pose
        for j in list(spec.joints):
            if j.type == mujoco.mjtJoint.mjJNT_HINGE and not any(j.name.endswith(x) for x in LEG):
                # a body without a joint is welded to its parent; turn it to the stand angle first
                b = j.parent
                angle = STAND.get(j.name, 0.0)
                if angle != 0.0:
                    import numpy as np
                    ax = np.array(j.axis, dtype=float)
                    ax /= np.linalg.norm(ax)
                    q = np.zeros(4)
                    mujoco.mju_axisAngle2Quat(q, ax, angle)
                    out = np.zeros(4)
                    mujoco.mju_mulQuat(out, np.array(b.quat, dtype=float), q)
                    b.quat = out
                spec.delete(j)
    for j in spec.joints:
        if j.type != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        j.armature = 0.002
        hinges.append(j.name)
        if j.name == "RHipYawPitch":
            continue  # driven through the coupling
        leg = any(j.name.endswith(s) for s in LEG)
        kp, kd = (80.0, 1.0) if leg else (50.0, 0.3)
        lim = 3.0 * efforts.get(j.name, 1.0)
        a = spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=kp, kv=kd)
        a.forcelimited, a.forcerange = True, [-lim, lim]
    spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name1="RHipYawPitch", name2="LHipYawPitch")
    m = spec.compile()
    return m, [m.actuator(i).name for i in range(m.nu)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nao-kick", default=os.path.join(ROOT, "target", "release", "nao-kick"))
    ap.add_argument("--episodes", type=int, default=24)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--robot", choices=["legs", "full"], default="legs",
                    help="legs: arms and head welded to the torso (nao-kick's default); full: 24 hinges")
    a = ap.parse_args()
    rows, ours = nao_kick_side(a.nao_kick, a.episodes, a.robot)
    sim_s = float(rows[-1]["time_s"]) + 0.01
    res = {"episode_sim_s": sim_s,
           "nao_kick": {"dt_s": 0.005, "episodes_per_s_1core": ours["kick_evals_per_s_1thread"],
                        "episodes_per_s_2cores": ours["kick_evals_per_s_2threads"],
                        # physics steps actually taken: 5 ms, and 0.5 ms for the strike's cycles
                        "steps_per_s_1core": ours.get("kick_steps_per_s_1thread",
                                                      ours["kick_evals_per_s_1thread"] * sim_s / 0.005)}}
    try:
        import mujoco
        import numpy as np
        from mujoco import rollout
    except ImportError:
        res["mujoco"] = None
        print(json.dumps(res, indent=2) if a.json else
              f"nao-kick: {res['nao_kick']['episodes_per_s_2cores']:.1f} episodes/s on 2 cores; "
              "MuJoCo not installed (pip install mujoco) — no comparison")
        return
    m, names = mujoco_model(mujoco, rows, a.robot)
    d = mujoco.MjData(m)
    # start in the stand pose, soles 0.1 mm above the floor
    for j in range(m.njnt):
        nm = m.joint(j).name
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            d.qpos[m.jnt_qposadr[j]] = STAND.get(nm, 0.0)
    d.qpos[2] = 0.4
    mujoco.mj_kinematics(m, d)
    sole_z = min(d.geom_xpos[g][2] - m.geom_size[g][2] for g in range(m.ngeom)
                 if m.geom_contype[g] and m.geom_bodyid[g] != m.body("ball").id
                 and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX)
    d.qpos[2] -= sole_z - 0.0001
    mujoco.mj_forward(m, d)
    state0 = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(m, d, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ticks = np.array([[float(r[f"{n}_cmd"]) for n in names] for r in rows])
    ctrl = np.repeat(ticks, 5, axis=0)[None, :, :]  # 10 ms commands at 2 ms steps
    nstep = ctrl.shape[1]

    def timed(datas, nbatch):
        rollout.rollout(m, datas, np.tile(state0, (nbatch, 1)), np.tile(ctrl, (nbatch, 1, 1)))
        ts = []
        for _ in range(5):
            t = time.perf_counter()
            st, _ = rollout.rollout(m, datas, np.tile(state0, (nbatch, 1)),
                                    np.tile(ctrl, (nbatch, 1, 1)))
            ts.append(time.perf_counter() - t)
        return nbatch / statistics.median(ts), st

    e1, st = timed(d, a.episodes)
    e2, _ = timed([mujoco.MjData(m), mujoco.MjData(m)], a.episodes)
    torso_z_end = float(st[0, -1, 1 + 2])  # FULLPHYSICS: time, qpos...
    res["robot"] = a.robot
    res["mujoco"] = {"version": mujoco.__version__, "dt_s": 0.002, "solver": "Newton", "nv": m.nv,
                     "steps_per_s_1core": e1 * nstep, "episodes_per_s_1core": e1,
                     "episodes_per_s_2cores": e2, "torso_z_end_m": torso_z_end,
                     "upright_at_end": torso_z_end > 0.25}
    res["ratio_2cores"] = res["nao_kick"]["episodes_per_s_2cores"] / e2
    res["ratio_1core"] = res["nao_kick"]["episodes_per_s_1core"] / e1
    if a.json:
        print(json.dumps(res, indent=2))
    else:
        n, mj = res["nao_kick"], res["mujoco"]
        print(f"episode: {sim_s:.2f} s simulated (kick + ball to rest)")
        print(f"nao-kick (Rapier, dt 5 ms, strike 0.5 ms): {n['steps_per_s_1core']:9.0f} steps/s, "
              f"{n['episodes_per_s_1core']:5.1f} episodes/s on 1 core, {n['episodes_per_s_2cores']:5.1f} on 2")
        print(f"MuJoCo {mj['version']} (dt 2 ms):   {mj['steps_per_s_1core']:9.0f} steps/s, "
              f"{e1:5.1f} episodes/s on 1 core, {e2:5.1f} on 2")
        print(f"ratio nao-kick / MuJoCo: {res['ratio_1core']:.2f} (1 core), {res['ratio_2cores']:.2f} (2 cores)")


if __name__ == "__main__":
    sys.exit(main())
