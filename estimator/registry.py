"""Contact estimators by name: the built-ins, and third-party ones from installed packages.

    from estimator import make_estimator, estimator_names
    est = make_estimator("momentum-hybrid", control_hz=500)   # the default

A factory is any callable ``factory(*, control_hz: float, **options) -> ContactEstimator``.
Register one in code (``register_estimator``) or, from a pip-installed package, through the
entry-point group ``quadimpact.estimators``::

    [project.entry-points."quadimpact.estimators"]
    my-detector = "my_package.detector:make_detector"

Every estimator ``make_estimator`` returns is wrapped in ``CheckedEstimator``, which holds
it to ``estimator.protocol``: outputs of the wrong shape or dtype, NaN or inf, or a negative
magnitude raise ``EstimatorError`` naming the estimator and what it returned.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib import metadata
from typing import Any

import numpy as np

from estimator.protocol import (
    N_LEGS,
    ContactEstimate,
    ContactEstimator,
    EstimatorError,
    EstimatorOptionsError,
    RobotDescription,
    SensorBlock,
)

ENTRY_POINT_GROUP = "quadimpact.estimators"
# The default: the physics-plus-ANN hybrid (the momentum observer with a network for what
# its rigid-body model lacks), which had the best any-link F1 of every estimator under random
# actions in the in-env grid (docs/estimators.md); at a rate its network is not shipped at,
# the momentum observer alone (``default_estimator``).
DEFAULT_ESTIMATOR = "momentum-hybrid"
MODEL_BASED_ESTIMATOR = "momentum-observer"
PAPER_ESTIMATOR = "ann-ukf"  # the paper's method; the envs' estimator before issue 32


def default_estimator(control_hz: float) -> str:
    """The default estimator's name at ``control_hz`` (Hz): ``DEFAULT_ESTIMATOR`` where its
    network is shipped (500 Hz and 1 kHz), else ``MODEL_BASED_ESTIMATOR``."""
    from estimator.hybrid import hybrid_path

    try:
        hybrid_path(control_hz)
    except FileNotFoundError:
        return MODEL_BASED_ESTIMATOR
    return DEFAULT_ESTIMATOR
# The built-ins, imported when first made (inverse-dynamics needs the simulator, so it
# lives in estimator_lab and arrives through this package's own entry point).
BUILTIN_ESTIMATORS: dict[str, str] = {
    "ann-ukf": "estimator.builtin:AnnUkfEstimator",
    "raw-residual": "estimator.builtin:RawResidualEstimator",
    "momentum-observer": "estimator.momentum:MomentumObserver",
    "momentum-hybrid": "estimator.hybrid:MomentumHybrid",
    "oracle": "estimator.builtin:OracleEstimator",
}
_REGISTERED: dict[str, Callable[..., Any] | str] = {}

Factory = Callable[..., ContactEstimator]


def register_estimator(name: str, factory: Factory | str, replace: bool = False) -> None:
    """Register ``factory`` (a callable, or ``"module:attribute"``) under ``name``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"an estimator's name must be a non-empty string, got {name!r}")
    if not replace and name in _all_factories():
        raise ValueError(f"an estimator named {name!r} is already registered; pass "
                         "replace=True to replace it")
    _REGISTERED[name] = factory


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _all_factories() -> dict[str, Any]:
    return {**BUILTIN_ESTIMATORS, **_entry_points(), **_REGISTERED}


def estimator_names() -> list[str]:
    """Every registered name: built-ins, entry points and ``register_estimator``'s."""
    return sorted(_all_factories())


def _load(name: str) -> Factory:
    factories = _all_factories()
    if name not in factories:
        raise ValueError(f"unknown estimator {name!r}; registered: "
                         f"{', '.join(estimator_names())} (a package registers one through "
                         f"the entry-point group {ENTRY_POINT_GROUP!r})")
    target = factories[name]
    try:
        if isinstance(target, metadata.EntryPoint):
            return target.load()
        if isinstance(target, str):
            module, _, attribute = target.partition(":")
            return getattr(importlib.import_module(module), attribute)
    except Exception as error:  # a broken plug-in: say which, keep the cause
        where = target.value if isinstance(target, metadata.EntryPoint) else target
        raise EstimatorError(f"estimator {name!r} ({where}) failed to load: "
                             f"{type(error).__name__}: {error}") from error
    return target


def make_estimator(
    estimator: str | ContactEstimator = DEFAULT_ESTIMATOR,
    control_hz: float = 500.0,
    options: dict[str, Any] | None = None,
) -> CheckedEstimator:
    """The estimator ``estimator`` (a registered name, or an object that follows the
    protocol) at ``control_hz`` (Hz), with the factory's ``options``, checked."""
    if isinstance(estimator, CheckedEstimator):
        estimator = estimator.inner
    if isinstance(estimator, str):
        name = estimator
        factory = _load(name)
        try:
            estimator = factory(control_hz=float(control_hz), **(options or {}))
        except TypeError as error:
            raise EstimatorOptionsError(f"estimator {name!r} rejected its options "
                                 f"{sorted(options or {})}: {error}") from error
    elif options:
        raise ValueError("options are for an estimator given by name; an estimator object "
                         "is already built")
    return CheckedEstimator(estimator, control_hz)


class CheckedEstimator:
    """An estimator held to ``estimator.protocol``: its outputs are checked on every block.

    Attributes ``name``, ``dt`` and ``has_std`` are the inner estimator's; ``inner`` is the
    estimator itself (its own methods and attributes, e.g. ``ImpactEstimator``'s).
    """

    def __init__(self, inner: Any, control_hz: float) -> None:
        name = getattr(inner, "name", type(inner).__name__)
        missing = [attr for attr in ("reset", "run") if not callable(getattr(inner, attr, None))]
        missing += [attr for attr in ("dt", "has_std") if not hasattr(inner, attr)]
        if missing:
            raise EstimatorError(f"estimator {name!r} ({type(inner).__name__}) lacks "
                                 f"{', '.join(missing)} of the ContactEstimator protocol "
                                 "(estimator.protocol)")
        if not np.isclose(float(inner.dt) * control_hz, 1.0, rtol=1e-6):
            raise EstimatorError(f"estimator {name!r} runs at dt = {inner.dt} s, not at the "
                                 f"control rate {control_hz:g} Hz (build it for that rate)")
        self.inner = inner
        self.name = str(name)
        self.dt = float(inner.dt)
        self.has_std = bool(inner.has_std)

    def reset(self, first: SensorBlock, robot: RobotDescription) -> None:
        self.inner.reset(first, robot)

    def run(self, block: SensorBlock) -> ContactEstimate:
        estimate = self.inner.run(block)
        check_estimate(self.name, estimate, block.n_ticks, self.has_std)
        return estimate

    def __getattr__(self, attribute: str) -> Any:  # the inner estimator's own API
        if attribute == "inner":
            raise AttributeError(attribute)
        return getattr(self.inner, attribute)


def check_estimate(name: str, estimate: Any, n_ticks: int, has_std: bool) -> None:
    """``EstimatorError`` unless ``estimate`` is a ``ContactEstimate`` of ``n_ticks`` ticks
    with the protocol's shapes, dtypes and finite values."""
    if not isinstance(estimate, ContactEstimate):
        raise EstimatorError(f"estimator {name!r} returned a {type(estimate).__name__} from "
                             "run(); it must return an estimator.protocol.ContactEstimate")
    fields = [("force", (n_ticks, N_LEGS, 2)), ("force_magnitude", (n_ticks, N_LEGS)),
              ("detected", (n_ticks, N_LEGS))]
    if has_std:
        fields.append(("force_std", (n_ticks, N_LEGS, 2)))
    elif estimate.force_std is not None:
        raise EstimatorError(f"estimator {name!r} returned force_std but declares "
                             "has_std = False")
    for field, shape in fields:
        value = getattr(estimate, field)
        if not isinstance(value, np.ndarray) or value.shape != shape:
            raise EstimatorError(f"estimator {name!r} returned {field} of shape "
                                 f"{np.shape(value)}; the protocol's is {shape} for a block "
                                 f"of {n_ticks} ticks")
        if field == "detected":
            if value.dtype != np.bool_:
                raise EstimatorError(f"estimator {name!r} returned detected of dtype "
                                     f"{value.dtype}; it must be bool")
            continue
        if value.dtype != np.float64:
            raise EstimatorError(f"estimator {name!r} returned {field} of dtype "
                                 f"{value.dtype}; it must be float64")
        if not np.all(np.isfinite(value)):
            raise EstimatorError(f"estimator {name!r} returned NaN or inf in {field} "
                                 f"({int(np.sum(~np.isfinite(value)))} values); the "
                                 "protocol forbids it (report missing data as no contact)")
        if field != "force" and np.any(value < 0):
            raise EstimatorError(f"estimator {name!r} returned a negative {field}")
