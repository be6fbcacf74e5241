"""Identification methods by name: what the monitor's ``method`` setting selects."""
from diagnostics.estimators.base import ModalEstimator

AUTO = 'auto'              # the setting's value that picks by the stream:
WITH_INPUT = 'frf'         # with a measured input,
OUTPUT_ONLY = 'ssi'        # output-only

_REGISTRY: dict[str, type[ModalEstimator]] = {}


def register(cls: type[ModalEstimator]) -> type[ModalEstimator]:
    """Make ``cls`` selectable as ``method=cls.name`` (usable as a class decorator).

    Raises
    ------
    ValueError
        When the name is 'auto' or is taken already.
    """
    name = cls.name
    if name == AUTO or name in _REGISTRY:
        raise ValueError(f'method name {name!r} is taken')
    _REGISTRY[name] = cls
    return cls


def unregister(name: str) -> None:
    """Remove a registered method (a test's toy estimator)."""
    del _REGISTRY[name]


def method_names() -> tuple[str, ...]:
    """Return the registered methods' names, in registration order."""
    return tuple(_REGISTRY)


def needs_input(method: str) -> bool:
    """Tell whether the method named ``method`` needs a measured input.

    False for 'auto' and for an unknown name, which resolve_method refuses.
    """
    cls = _REGISTRY.get(method)
    return cls is not None and cls.needs_input


def resolve_method(method: str, has_input: bool) -> type[ModalEstimator]:
    """Return the estimator class the setting ``method`` names.

    On a stream with or without a measured input ('auto': WITH_INPUT or OUTPUT_ONLY).

    Raises
    ------
    ValueError
        An unknown name, or a method that needs an input on an output-only stream.
    """
    name = method
    if name == AUTO:
        name = WITH_INPUT if has_input else OUTPUT_ONLY
    cls = _REGISTRY.get(name)
    if cls is None:
        raise ValueError(f'unknown method {method!r}')
    if cls.needs_input and not has_input:
        raise ValueError(f'method {name!r} needs an input channel')
    return cls
