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
# # Your robot: from its URDF to M, C, G, a rollout — and a check against MuJoCo
#
# Any fixed-base robot described by a URDF (or an MJCF) becomes a `dynamo.System` in one line:
# `dynamo.systems.from_urdf("robot.urdf")`. Meshes are never read: dynamics needs the joints
# and the inertials only. Here: the Franka Emika Panda of the `example-robot-data` package
# (7 arm joints and 2 finger joints). On the command line the same check is
# `dynamo verify --urdf robot.urdf`, and `dynamo export-mjcf --urdf robot.urdf -o robot.xml`
# writes it for MuJoCo's viewer.

# %%
import importlib.metadata
import xml.etree.ElementTree as ET

import jax
import matplotlib.pyplot as plt
import numpy as np

jax.config.update("jax_enable_x64", True)

import dynamo

robots = importlib.metadata.distribution("example-robot-data").locate_file(
    "cmeel.prefix/share/example-robot-data/robots")
urdf = str(robots / "panda_description/urdf/panda.urdf")
panda = dynamo.systems.from_urdf(urdf)
print(panda)
print("coordinates:", panda.q_names)

# %% [markdown]
# ## M, C, G at a state
# The parameters are the file's inertials, keyed by link name (`"panda_link3/m"`, the first
# moments `"panda_link3/mx"`…, the inertia about the link origin `"panda_link3/Ixx"`…), plus
# each joint's armature, damping and friction loss and the gravity vector.

# %%
np.set_printoptions(precision=3, suppress=True, linewidth=120)
q = np.array([0.1, -0.4, 0.2, -1.8, 0.3, 1.5, 0.6, 0.02, 0.02])
qd = np.array([0.3, -0.2, 0.4, 0.1, -0.5, 0.2, 0.3, 0.0, 0.0])
print("M(q), kg m^2 / kg:\n", np.asarray(panda.mass_matrix(q)))
print("C(q, qd):\n", np.asarray(panda.coriolis_matrix(q, qd)))
print("G(q), N m / N:", np.asarray(panda.gravity(q)))
print("link 3 mass:", panda.params["panda_link3/m"], "kg")

# %% [markdown]
# ## A short rollout
# 200 RK4 steps of 1 ms, unactuated: the arm starts to fall under gravity.

# %%
traj = dynamo.simulate(panda, q, qd, dt=1e-3, steps=200, save_every=1)
print("samples:", traj.q.shape, " q at t = 0.2 s:", np.asarray(traj.q[-1]))

# %% [markdown]
# ## The same file in MuJoCo
# MuJoCo reads the URDF itself, once its visuals and collisions are removed (no meshes
# needed) and a `<mujoco><compiler .../>` element keeps the file's inertias as written. We
# compare M(q) and the bias C(q, q̇) q̇ + G(q) along the rollout, coordinates matched by
# joint name. `dynamo verify --urdf` does this for q̈ and τ too, and against Pinocchio.

# %%
import mujoco

root = ET.parse(urdf).getroot()
for link in root.iter("link"):
    for tag in ("visual", "collision"):
        for el in link.findall(tag):
            link.remove(el)
ET.SubElement(ET.SubElement(root, "mujoco"), "compiler", discardvisual="true", fusestatic="true",
              balanceinertia="false", inertiafromgeom="false")
m = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
d = mujoco.MjData(m)
dofs = [m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in panda.q_names]

Q, QD = np.asarray(traj.q), np.asarray(traj.qd)
M_dyn, b_dyn = np.asarray(panda.mass_matrix(Q)), np.asarray(panda.bias(Q, QD))
M_mj, b_mj = np.zeros_like(M_dyn), np.zeros_like(b_dyn)
full = np.zeros((m.nv, m.nv))
for k in range(len(Q)):
    d.qpos[dofs], d.qvel[dofs] = Q[k], QD[k]
    mujoco.mj_forward(m, d)
    mujoco.mj_fullM(m, d, full)
    M_mj[k], b_mj[k] = full[np.ix_(dofs, dofs)], d.qfrc_bias[dofs]
err_M = np.abs(M_dyn - M_mj).max(axis=(1, 2)) / np.abs(M_mj).max()
err_b = np.abs(b_dyn - b_mj).max(axis=1) / np.abs(b_mj).max()
print(f"max relative error along the rollout: M {err_M.max():.1e}, bias {err_b.max():.1e}")

# %%
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.5))
ax1.plot(np.asarray(traj.t), Q[:, :7])
ax1.set_xlabel("t (s)")
ax1.set_ylabel("q (rad)")
ax1.set_title("Panda, unactuated, 200 RK4 steps")
ax1.legend(panda.q_names[:7], fontsize=7)
ax2.semilogy(np.asarray(traj.t), np.maximum(err_M, 1e-17), label="M(q)")
ax2.semilogy(np.asarray(traj.t), np.maximum(err_b, 1e-17), label="C(q, qd) qd + G(q)")
ax2.set_xlabel("t (s)")
ax2.set_ylabel("relative error vs MuJoCo")
ax2.set_ylim(1e-17, 1e-12)
ax2.legend()
fig.tight_layout()
plt.show()
