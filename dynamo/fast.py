"""Fast batched dynamics and RK4 rollouts: ``dynamo.fast.dynamics``, ``forward_dynamics``,
``rollout`` … with a ``form`` (``"engine"``, ``"linearized"``, ``"jacobian"``, ``"aba"``,
``"trigonometric"``, ``"trigonometric_compact"``, ``"auto"``) and a
``layout`` (``"batch_first"`` or ``"batch_last"``). See :mod:`dynamo._fast`.

The trigonometric forms' plans are kept across processes in the folder that the environment
variable ``DYNAMO_PLAN_CACHE`` (:data:`PLAN_CACHE_ENV`) names, when it is set
(``dynamo run`` and ``dynamo verify`` default it to :func:`default_plan_cache`)."""

from dynamo._fast import (  # noqa: F401
    FORMS,
    LAYOUTS,
    PLAN_CACHE_ENV,
    TRIG_FORMS,
    default_plan_cache,
    dynamics,
    forward_dynamics,
    inverse_dynamics,
    inverse_dynamics_function,
    mass_matrix,
    rollout,
    rollout_function,
)
from dynamo._core.fastdyn import UNROLL_MAX, cholesky_solve  # noqa: F401

__all__ = ["FORMS", "LAYOUTS", "PLAN_CACHE_ENV", "TRIG_FORMS", "default_plan_cache", "dynamics", "forward_dynamics", "inverse_dynamics", "inverse_dynamics_function",
           "mass_matrix", "rollout",
           "rollout_function", "cholesky_solve", "UNROLL_MAX"]
