"""Inertial-parameter identification (exact autodiff regressors, base parameters, estimators).

See :mod:`dynamo._identify` for the implementations and ``configs/identify_*.toml`` for the
experiments. From a user's recorded log (``dynamo identify``): :func:`from_log`
(:mod:`dynamo._identify_data`), an excitation for a real robot: :func:`excite`; the robot
written back as URDF with identified parameters: :func:`write_urdf`.
"""

from dynamo._identify import (  # noqa: F401
    BaseParameters,
    CoefficientMap,
    LeastSquaresResult,
    base_parameters,
    coefficient_map,
    equations,
    fourier_trajectory,
    least_squares,
    physically_consistent_fit,
    projected_input,
    regressor,
    savgol_derivatives,
    simulation_error_fit,
    stacked_equations,
    stacked_regressor,
    torque_offset,
    true_pi,
)
from dynamo._identify import __all__ as _core_all
from dynamo._identify_data import (  # noqa: F401
    FIT_TERMS,
    LogIdentification,
    excite,
    from_log,
    read_log,
    write_log_csv,
    write_trajectory_csv,
)
from dynamo._urdf_write import urdf_text, write_urdf  # noqa: F401

__all__ = list(_core_all) + [
    "FIT_TERMS",
    "LogIdentification",
    "excite",
    "from_log",
    "read_log",
    "write_log_csv",
    "write_trajectory_csv",
    "urdf_text",
    "write_urdf",
]
