# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Identify your robot from a recorded log
#
# A robot description (URDF or MJCF) and a log recorded on the robot — time, joint positions,
# joint torques — give the robot's inertial and friction parameters, how well they predict
# torque, and a model to simulate. On the command line:
#
#     dynamo excite --robot robot.urdf --out traj.csv            # a trajectory to send to the robot
#     dynamo identify --robot robot.urdf --data log.csv --out report/
#
# Here the "robot" is the UR5 of `example-robot-data` simulated by **MuJoCo** (not by dynamo:
# no inverse crime), with armature, viscous damping and friction loss set in MuJoCo's model, a
# PD loop tracking the excitation, and sensor noise on the positions (1e-5 rad) and the torques
# (1 % of each joint's RMS torque).

# %%
import importlib.metadata
import os
import re
import tempfile

import jax
import matplotlib.pyplot as plt
import mujoco
import numpy as np

jax.config.update("jax_enable_x64", True)

import dynamo
from dynamo import identify

robots = importlib.metadata.distribution("example-robot-data").locate_file(
    "cmeel.prefix/share/example-robot-data/robots")
urdf = str(robots / "ur_description/urdf/ur5_robot.urdf")
ur5 = dynamo.systems.from_urdf(urdf)
print(ur5, "\njoint limits (rad):\n", ur5.chain.ranges)

# %% [markdown]
# ## 1. An excitation trajectory
# A finite Fourier series at rest at t = 0, inside position, velocity and acceleration limits
# (here tighter than the file's). `dynamo excite` (or `identify.excite(..., steps=200)`)
# optimizes its coefficients for the condition number of the base regressor; this notebook
# keeps the random start (`steps=0`) to stay quick.

# %%
traj = identify.excite(ur5, harmonics=5, base_frequency=0.1, rate=250.0, qd_max=1.0, qdd_max=2.5,
                       q_min=[-2, -2.5, -2, -2.5, -2, -2], q_max=[2, 0.5, 2, 0.5, 2, 2], steps=0, seed=1, grid=60)
print(f"condition number {traj['condition_number']:.4g}, {traj['n_base_params']} base parameters")
folder = tempfile.mkdtemp()
identify.write_trajectory_csv(os.path.join(folder, "traj.csv"), traj)
plt.figure(figsize=(8, 2.5))
plt.plot(traj["t"], traj["q"])
plt.xlabel("t (s)")
plt.ylabel("q (rad)")
plt.title("excitation")
plt.show()

# %% [markdown]
# ## 2. The "robot": MuJoCo, PD tracking, noisy sensors
# MuJoCo compiles the URDF (visuals dropped); its own feed-forward (`mj_inverse`) plus PD
# feedback, RK4 at 1 kHz, sampled at 250 Hz. The torque recorded at a sample is the mean of
# the two held values that meet there.

# %%
text = re.sub(r"<visual>.*?</visual>|<collision>.*?</collision>", "", open(urdf).read(), flags=re.S)
text = text.replace("</robot>", '<mujoco><compiler discardvisual="true" fusestatic="true" balanceinertia="false" '
                                'inertiafromgeom="false"/></mujoco></robot>')
truth = {"armature": np.linspace(0.05, 0.01, 6), "damping": np.linspace(2.0, 0.3, 6),
         "frictionloss": np.array([0.2, 1.5, 0.7, 0.05, 0.05, 0.02])}
m = mujoco.MjModel.from_xml_string(text)
for k, v in truth.items():
    getattr(m, f"dof_{k}")[:] = v
sub, rate = 4, 250.0
m.opt.timestep = 1 / (rate * sub)
m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT | mujoco.mjtDisableBit.mjDSBL_CONTACT
d, d_ff = mujoco.MjData(m), mujoco.MjData(m)
t_fine = np.arange((traj["t"].size - 1) * sub + 1) * m.opt.timestep
ref = [np.stack([np.interp(t_fine, traj["t"], x[:, j]) for j in range(6)], 1) for x in (traj["q"], traj["qd"], traj["qdd"])]
d.qpos[:], d.qvel[:] = ref[0][0], ref[1][0]
q_log, tau_log, prev = [], [], None
for j in range(t_fine.size):
    d_ff.qpos[:], d_ff.qvel[:], d_ff.qacc[:] = ref[0][j], ref[1][j], ref[2][j]
    mujoco.mj_inverse(m, d_ff)
    tau = d_ff.qfrc_inverse + 400 * (ref[0][j] - d.qpos) + 40 * (ref[1][j] - d.qvel)
    if j % sub == 0:
        q_log.append(d.qpos.copy())
        tau_log.append(tau if prev is None else 0.5 * (prev + tau))
    d.qfrc_applied[:] = tau
    mujoco.mj_step(m, d)
    prev = tau
q_log, tau_log = np.array(q_log), np.array(tau_log)
rng = np.random.default_rng(0)
q_meas = q_log + 1e-5 * rng.standard_normal(q_log.shape)
tau_meas = tau_log + 0.01 * np.sqrt(np.mean(tau_log**2, 0)) * rng.standard_normal(tau_log.shape)
log = identify.write_log_csv(os.path.join(folder, "log.csv"), traj["t"], q_meas, tau_meas, ur5.q_names)
print(open(log).readline()[:160], "...")

# %% [markdown]
# ## 3. Identify from the CSV
# Butterworth zero-phase filter (10 Hz), q̇ and q̈ by differentiation, base parameters by
# pivoted QR, OLS then WLS with standard errors, a physically consistent fit of the full
# parameters, validation on the last 20 % of the log. `min_speed` leaves out the equations of
# joints moving slower than 0.05 rad/s: there MuJoCo's friction loss (a soft constraint with
# stiction) is not the smooth `tanh(q̇/v_f)` of the model.

# %%
true = {f"{j}/{key}": truth[mj][k] for k, j in enumerate(ur5.q_names)
        for key, mj in (("armature", "armature"), ("damping", "damping"), ("friction", "frictionloss"))}
result = identify.from_log(ur5, log, true_params=true, min_speed=0.05, physical_steps=1500)
print(result.summary())

# %%
report = result.write(os.path.join(folder, "report"))
print(sorted(os.listdir(report)))
fig, axes = plt.subplots(1, 2, figsize=(12, 5))
for ax, name in zip(axes, ("heldout_torque.png", "base_parameters.png")):
    ax.imshow(plt.imread(os.path.join(report, name)))
    ax.axis("off")
plt.show()

# %% [markdown]
# The identified robot is written back as `identified.urdf` (the moving links' inertials, the
# joints' damping and friction) and `identified.xml` (MJCF, with the armature too): load it
# like any robot.

# %%
back = dynamo.systems.from_urdf(os.path.join(report, "identified.urdf"))
q = np.array([0.2, -1.0, 1.2, -0.8, 0.4, 0.1])
print("M from the identified URDF vs the result's params (armature aside):",
      np.abs(np.asarray(back.mass_matrix(q)) - np.asarray(ur5.mass_matrix(
          q, params={**result.params, **{f"{j}/armature": 0.0 for j in ur5.q_names}}))).max())
