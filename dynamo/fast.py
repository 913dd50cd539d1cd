"""Fast batched dynamics and RK4 rollouts: ``dynamo.fast.dynamics``, ``forward_dynamics``,
``rollout`` … with a ``form`` (``"engine"``, ``"linearized"``, ``"jacobian"``, ``"aba"``,
``"trigonometric"``, ``"trigonometric_compact"``, ``"auto"``) and a
``layout`` (``"batch_first"`` or ``"batch_last"``). See :mod:`dynamo._fast`."""

from dynamo._fast import (  # noqa: F401
    FORMS,
    LAYOUTS,
    TRIG_FORMS,
    dynamics,
    forward_dynamics,
    inverse_dynamics,
    inverse_dynamics_function,
    mass_matrix,
    rollout,
    rollout_function,
)
from dynamo._core.fastdyn import UNROLL_MAX, cholesky_solve  # noqa: F401

__all__ = ["FORMS", "LAYOUTS", "TRIG_FORMS", "dynamics", "forward_dynamics", "inverse_dynamics", "inverse_dynamics_function",
           "mass_matrix", "rollout",
           "rollout_function", "cholesky_solve", "UNROLL_MAX"]
