"""A cheaper ``__init__`` for the frozen, slotted dataclasses made every control cycle.

A frozen dataclass's generated ``__init__`` sets each field through
``object.__setattr__`` (it must step past the class's own ``__setattr__``, which
refuses). The lock-step cycle builds about a dozen such values (the controller's
state and output, the reference, the measurement, the sensor sample; the
controller's state has 19 fields). ``quick_init`` replaces that ``__init__`` with
one that calls each slot's own descriptor, which is what ``object.__setattr__``
ends in, without the lookup on the way. The class,
its fields, their order and defaults, equality, hashing, ``repr`` and the
refusal to assign after construction stay the dataclass's.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any, TypeVar

T = TypeVar("T")


def quick_init(cls: type[T]) -> type[T]:
    """Give the frozen, slotted dataclass ``cls`` a descriptor-setting ``__init__``.

    Only plain fields are supported (positional or with a default): a
    ``__post_init__``, a default factory, ``InitVar``, keyword-only or ``init=False``
    fields raise ``TypeError`` rather than being handled differently from the
    dataclass. The dataclass's own ``__init__`` stays as ``reference_init``, for tests.
    """
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__name__}: quick_init is for frozen, slotted dataclasses")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__}: quick_init does not call __post_init__")
    names: list[str] = []
    namespace: dict[str, Any] = {}
    signature: list[str] = []
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]  # checked just above
        if not f.init or f.kw_only or f.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{f.name}: quick_init takes plain fields only")
        names.append(f.name)
        namespace[f"_set_{f.name}"] = cls.__dict__[f.name].__set__
        if f.default is dataclasses.MISSING:
            signature.append(f.name)
        else:
            namespace[f"_default_{f.name}"] = f.default
            signature.append(f"{f.name}=_default_{f.name}")
    if list(inspect.signature(cls.__init__).parameters)[1:] != names:  # an InitVar
        raise TypeError(f"{cls.__name__}: quick_init takes plain fields only")
    body = "".join(f"    _set_{n}(self, {n})\n" for n in names) or "    pass\n"
    exec(f"def __init__(self, {', '.join(signature)}):\n{body}", namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    init.__annotations__ = dict(cls.__init__.__annotations__)  # the same signature
    init.reference_init = cls.__init__
    cls.__init__ = init  # type: ignore[method-assign]
    return cls


__all__ = ["quick_init"]
