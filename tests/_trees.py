"""Test data for the URDF/MJCF loaders: third-party robot files (the ``example-robot-data``
package) and random kinematic trees written as MJCF here, independently of dynamo's
own MJCF writer, so that MuJoCo reads them as a user's file."""

from __future__ import annotations

import importlib.metadata
import re

import numpy as np

ROBOTS = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",
    "so101": "so_arm_description/urdf/so101.urdf",
    "allegro": "allegro_hand_description/urdf/allegro_right_hand.urdf",
}


def robot_path(name: str) -> str:
    """Path of a URDF shipped by ``example-robot-data``."""
    root = importlib.metadata.distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots"
    )
    return str(root / ROBOTS[name])


def urdf_for_mujoco(text: str) -> str:
    """A URDF that MuJoCo compiles without its meshes, with the file's inertials as written."""
    text = re.sub(r"<visual>.*?</visual>|<collision>.*?</collision>", "", text, flags=re.S)
    return text.replace(
        "</robot>",
        '<mujoco><compiler discardvisual="true" fusestatic="true" '
        'balanceinertia="false" inertiafromgeom="false"/></mujoco></robot>',
    )


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in np.atleast_1d(v))


def random_tree_mjcf(
    n: int, seed: int, *, armature: bool = True, damping: bool = True, frictionloss: bool = False
) -> str:
    """MJCF text of a random tree of ``n`` jointed bodies: random branching, hinge and slide
    joints with axes in any direction (hinges through an off-origin point), one body with two
    joints, welded (joint-less) bodies that must be fused, full random inertias, a base
    placed off the world origin, and random armature/damping (and friction loss)."""
    rng = np.random.default_rng(seed)

    def quat():
        q = rng.normal(size=4)
        return q / np.linalg.norm(q)

    def inertial():
        mass = rng.uniform(0.2, 3.0)
        dims = rng.uniform(0.03, 0.3, 3)
        principal = (
            mass
            / 12
            * np.array([dims[1] ** 2 + dims[2] ** 2, dims[0] ** 2 + dims[2] ** 2, dims[0] ** 2 + dims[1] ** 2])
        )
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        I = Q @ np.diag(principal) @ Q.T  # noqa: E741
        full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        return f'<inertial pos="{_fmt(rng.uniform(-0.1, 0.1, 3))}" mass="{mass!r}" fullinertia="{_fmt(full)}"/>'

    def joint(k, kind):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        extra = ""
        if armature:
            extra += f' armature="{rng.uniform(0.0, 0.05)!r}"'
        if damping:
            extra += f' damping="{rng.uniform(0.0, 0.5)!r}"'
        if frictionloss:
            extra += f' frictionloss="{rng.uniform(0.0, 0.3)!r}"'
        lim = ' range="-2 2"' if kind == "hinge" else ' range="-0.3 0.3"'
        return (
            f'<joint name="j{k}" type="{kind}" axis="{_fmt(axis)}" pos="{_fmt(rng.uniform(-0.05, 0.05, 3))}"'
            f' limited="true"{lim}{extra}/>'
        )

    parent = [-1] + [int(rng.integers(-1 if i < 2 else 0, i)) for i in range(1, n)]
    children = {i: [c for c in range(n) if parent[c] == i] for i in range(-1, n)}
    joints = [0]

    def body(i, depth):
        kinds = ["hinge" if rng.uniform() < 0.7 else "slide"]
        if i == 1:
            kinds.append("hinge")  # a body with two joints
        js = ""
        for kind in kinds:
            js += joint(joints[0], kind)
            joints[0] += 1
        inner = "".join(body(c, depth + 1) for c in children[i])
        if i % 3 == 2:  # a welded child: fused into this body
            inner += (
                f'<body name="w{i}" pos="{_fmt(rng.uniform(-0.2, 0.2, 3))}" quat="{_fmt(quat())}">{inertial()}</body>'
            )
        return (
            f'<body name="b{i}" pos="{_fmt(rng.uniform(-0.3, 0.3, 3))}" quat="{_fmt(quat())}">'
            f"{js}{inertial()}{inner}</body>"
        )

    roots = "".join(body(c, 0) for c in children[-1])
    return (
        f'<mujoco model="tree{n}_{seed}"><compiler angle="radian"/>'
        '<option gravity="0.3 -0.2 -9.81" timestep="0.001" integrator="RK4"><flag contact="disable"/></option>'
        f'<worldbody><body name="base" pos="0.1 -0.2 0.5" quat="{_fmt(quat())}">{roots}</body></worldbody></mujoco>'
    )
