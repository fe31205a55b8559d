#!/usr/bin/env python3
"""The README's table "Motor model vs measured angles in the ZMP estimate", measured anew.

Builds each setting as a variant of the shipped configs (configs/world.toml, configs/motors.toml)
in a temporary folder, runs `nao-kick kick --trials N` on both legs with it, and prints the ZMP
and COM errors of the two shadow estimators (RMS over single support, left / right) as a
Markdown table. Standard library only.

    cargo build --release
    python3 sim/scripts/estimator_table.py [--nao-kick target/release/nao-kick] [--trials 30]
"""

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
WORLD = (ROOT / "configs/world.toml").read_text()
MOTORS = (ROOT / "configs/motors.toml").read_text()
MOTORS_SIM = (ROOT / "configs/motors_sim.toml").read_text()


def world(**subs):
    """The shipped world with the URDF path made absolute and `subs` (old line start → new line)."""
    text = WORLD.replace('urdf = "robot/nao_v5.urdf"', f'urdf = "{ROOT / "configs/robot/nao_v5.urdf"}"')
    for old, new in subs.items():
        pattern = re.compile("^" + re.escape(old) + ".*$", re.M)
        if not pattern.search(text):
            sys.exit(f"configs/world.toml has no line starting with `{old}`")
        text = pattern.sub(new, text, count=1)
    return text


def model(motor_sub=None, sensor_s=None, motors_text=MOTORS):
    """A model file (`--model`): the shipped motors (or `motors_text`, with `motor_sub` applied)
    and the world's actuator and turf sections."""
    motors = motors_text[motors_text.index("[joints."):].replace("[joints.", "[motors.")
    if motor_sub:
        motors = re.sub(motor_sub[0], motor_sub[1], motors)
    actuator = WORLD[WORLD.index("[actuator]"):WORLD.index("# The kick engine")]
    if sensor_s is not None:
        actuator = actuator.replace("delay = { delay_s = 0.03 }", f"delay = {{ delay_s = 0.03, sensor_s = {sensor_s} }}")
    turf = re.search(r"rolling_resistance = ([0-9.]+)", WORLD[WORLD.index("[turf]"):]).group(1)
    return (f'source = "estimator_table.py"\n\n{motors}\n{actuator}\n'
            f"[turf]\nrolling_resistance = {turf}\nviscous_drag_per_s = 0.0\n")


SETTINGS = [
    ("defaults", {}),
    ("γ from the estimator's own angles", {"world": world(expected_from_kinematics="expected_from_kinematics = true")}),
    ("same, tilt term in the direction a tilt moves the COM",
     {"world": world(expected_from_kinematics="expected_from_kinematics = true",
                     tilt_gain_m_per_rad="tilt_gain_m_per_rad = [-0.030, 0.030]")}),
    ("COM acceleration: the IMU's plus the COM's relative to the torso",
     {"world": world(com_accel_imu_plus_relative="com_accel_imu_plus_relative = true")}),
    ("readings 10 ms old", {"world": world(**{"delay = {": "delay = { delay_s = 0.03, sensor_s = 0.01 }"})}),
    ("readings 20 ms old", {"world": world(**{"delay = {": "delay = { delay_s = 0.03, sensor_s = 0.02 }"})}),
    ("same, the model predicting the true angle",
     {"model": model(motor_sub=(r"delay_s = 0\.03", "delay_s = 0.01"), sensor_s=0.02)}),
    ("whole-body ZMP instead of the cart-table model", {"world": world(whole_body="whole_body = true")}),
    ("motors fitted to the simulated robot", {"model": model(motors_text=MOTORS_SIM)}),
    ("both", {"world": world(whole_body="whole_body = true"), "model": model(motors_text=MOTORS_SIM)}),
    ("load compliance in the motor model",
     {"model": model(motor_sub=(r"(delay_s = 0\.03)", r"\1\ncompliance_rad_per_nm = 0.0125"))}),
    ("whole-body ZMP and load compliance",
     {"world": world(whole_body="whole_body = true"),
      "model": model(motor_sub=(r"(delay_s = 0\.03)", r"\1\ncompliance_rad_per_nm = 0.0125"))}),
    ("same, motors fitted to the simulated robot",
     {"world": world(whole_body="whole_body = true"),
      "model": model(motor_sub=(r"(delay_s = 0\.03)", r"\1\ncompliance_rad_per_nm = 0.0125"),
                     motors_text=MOTORS_SIM)}),
]

KEYS = ["zmp_estimate_rms_model_m", "zmp_estimate_rms_measured_m", "com_estimate_rms_model_m",
        "com_estimate_rms_measured_m"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--nao-kick", default=str(ROOT / "target/release/nao-kick"))
    ap.add_argument("--trials", type=int, default=30)
    a = ap.parse_args()
    print("| setting | falls (L/R) | ZMP, motor model | ZMP, measured angles | COM, motor model | COM, measured |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i, (name, files) in enumerate(SETTINGS):
            opts = []
            for kind, text in files.items():
                f = tmp / f"{kind}{i}.toml"
                f.write_text(text)
                opts += [f"--{kind}", str(f)]
            per_leg = []
            for leg in ("left", "right"):
                out = tmp / f"out{i}{leg}"
                subprocess.run([a.nao_kick, *opts, "kick", "--leg", leg, "--trials", str(a.trials), "--out", str(out)],
                               check=True, capture_output=True)
                per_leg.append(json.loads((out / "summary.json").read_text()))
            cells = [" / ".join(f"{d[k] * 1e3:.1f}" for d in per_leg) + " mm" for k in KEYS]
            falls = "/".join(str(d["falls"]) for d in per_leg)
            print(f"| {name} | {falls} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
