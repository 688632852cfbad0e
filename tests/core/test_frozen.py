"""``quick_init``: the same objects as the dataclass's own ``__init__``, faster."""

from __future__ import annotations

import dataclasses
import inspect
import pickle
from dataclasses import InitVar, dataclass, field

import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_emulator.sensors import ChainState, SensorSample
from hil_bench.bus.frames import ActuatorCommand, Encoders, JointTorques, Received
from hil_bench.control import ControllerState, ControlOutput, Measurement, Reference
from hil_bench.core.frozen import quick_init

QUICK = [ControllerState, ControlOutput, Measurement, Reference, SensorSample, ChainState]
QUICK += [ActuatorCommand, Encoders, JointTorques, Received]  # the codec builds them too


@pytest.mark.parametrize("cls", QUICK, ids=lambda c: c.__name__)
def test_the_hot_path_values_have_the_quick_init(cls: type) -> None:
    assert hasattr(cls.__init__, "reference_init")


@pytest.mark.parametrize("cls", QUICK, ids=lambda c: c.__name__)
@given(data=st.data())
def test_quick_init_builds_what_the_dataclass_init_builds(cls: type, data: st.DataObject) -> None:
    """Positional, keyword, defaulted: every field as the reference ``__init__`` sets it."""
    fields = dataclasses.fields(cls)
    values = [
        data.draw(st.one_of(st.floats(allow_nan=False), st.integers(), st.none())) for _ in fields
    ]
    required = sum(f.default is dataclasses.MISSING for f in fields)
    n = data.draw(st.integers(required, len(fields)))
    as_kwargs = data.draw(st.booleans())
    args, kwargs = (
        (values[:n], {})
        if not as_kwargs
        else ([], {f.name: v for f, v in zip(fields, values[:n], strict=False)})
    )
    quick = cls(*args, **kwargs)
    reference = object.__new__(cls)
    cls.__init__.reference_init(reference, *args, **kwargs)
    for f in fields:
        assert getattr(quick, f.name) is getattr(reference, f.name)
    assert quick == reference and repr(quick) == repr(reference)
    assert pickle.loads(pickle.dumps(quick)) == quick
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(quick, fields[0].name, 1)


def test_quick_init_refuses_what_it_would_not_do_as_the_dataclass_does() -> None:
    @dataclass(frozen=True, slots=True)
    class Post:
        a: int

        def __post_init__(self) -> None:
            pass

    @dataclass(frozen=True, slots=True)
    class Factory:
        a: list[int] = field(default_factory=list)

    @dataclass(frozen=True, slots=True)
    class Init:
        a: int
        b: InitVar[int]

    @dataclass(frozen=True, slots=True)
    class KwOnly:
        a: int = field(kw_only=True)

    @dataclass(slots=True)
    class Mutable:
        a: int

    @dataclass(frozen=True)
    class NoSlots:
        a: int

    for cls in (Post, Factory, Init, KwOnly, Mutable, NoSlots):
        with pytest.raises(TypeError):
            quick_init(cls)


def test_missing_and_extra_arguments_raise_as_they_did() -> None:
    with pytest.raises(TypeError):
        Reference(0.0, (1.0, 2.0))  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        Measurement((1.0, 2.0), (3.0, 4.0), 1, 2)  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        Measurement((1.0, 2.0), joint_deg=(3.0, 4.0))  # type: ignore[misc]


@pytest.mark.parametrize("cls", QUICK, ids=lambda c: c.__name__)
def test_quick_init_keeps_the_signature_and_its_annotations(cls: type) -> None:
    assert inspect.signature(cls.__init__) == inspect.signature(cls.__init__.reference_init)
