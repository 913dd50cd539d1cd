"""Forms: the exact algorithms that compute a system's M, bias, q̈ and τ, as objects.

``Engine()``, ``Linearized()``, ``Jacobian()``, ``ArticulatedBody()``, ``Trigonometric()``
and ``Trigonometric(compact=True)``; :func:`auto` picks one for a model and says why
(``auto(system, explain=True)``). Pass a form (or its name) as ``form=`` to the ``System``
methods, :func:`dynamo.simulate`, :mod:`dynamo.fast` and :func:`dynamo.compiled`. See
:mod:`dynamo._forms`.
"""

from dynamo._forms import (  # noqa: F401
    AUTO_TRIG_COMPACT_ABOVE_TERMS,
    AUTO_TRIG_MAX_SAMPLES,
    AUTO_TRIG_TRACED_MAX_SAMPLES,
    AUTO_TRIG_TRACED_MAX_TERMS,
    FORM_NAMES,
    ArticulatedBody,
    Engine,
    Form,
    FormData,
    Jacobian,
    Linearized,
    Trigonometric,
    auto,
    get,
)

__all__ = [
    "ArticulatedBody",
    "Engine",
    "Form",
    "FormData",
    "Jacobian",
    "Linearized",
    "Trigonometric",
    "auto",
    "get",
    "FORM_NAMES",
    "AUTO_TRIG_COMPACT_ABOVE_TERMS",
    "AUTO_TRIG_MAX_SAMPLES",
    "AUTO_TRIG_TRACED_MAX_SAMPLES",
    "AUTO_TRIG_TRACED_MAX_TERMS",
]
