"""Fast batched dynamics and RK4 rollouts of a model (a System or a rigid chain) in a chosen
form and batch layout: ``dynamo.fast.dynamics``, ``mass_matrix``, ``forward_dynamics``,
``inverse_dynamics``, ``rollout`` … See :mod:`dynamo._fast`; the forms are in
:mod:`dynamo.forms`.

The trigonometric forms' plans are kept across processes in the folder that the environment
variable ``DYNAMO_PLAN_CACHE`` (:data:`PLAN_CACHE_ENV`) names, when it is set
(``dynamo run`` and ``dynamo verify`` default it to :func:`default_plan_cache`)."""

from dynamo._fast import (  # noqa: F401
    FORMS,
    LAYOUTS,
    PLAN_CACHE_ENV,
    default_plan_cache,
    dynamics,
    forward_dynamics,
    inverse_dynamics,
    inverse_dynamics_function,
    mass_matrix,
    rollout,
    rollout_function,
    trig_plan,
)

__all__ = [
    "FORMS",
    "LAYOUTS",
    "PLAN_CACHE_ENV",
    "default_plan_cache",
    "dynamics",
    "forward_dynamics",
    "inverse_dynamics",
    "inverse_dynamics_function",
    "mass_matrix",
    "rollout",
    "rollout_function",
    "trig_plan",
]
