"""Parameter specifications: one table per node, declared with descriptors (description,
range) and validated by the same code with or without a ROS graph.

A node module lists its parameters as ``ParamSpec`` rows; ``declare_all`` turns them into
``declare_parameter`` calls with ``ParameterDescriptor``s (``FloatingPointRange`` /
``IntegerRange``), and ``check_value`` gives the one-line reason a value is rejected (the
on-set-parameters callbacks return it in ``SetParametersResult.reason``). The launch-file
test reads the same tables.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Iterable, Sequence

from ..errors import InputError


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    min: float | int | None = None
    max: float | int | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    length: int | None = None  # for double arrays

    @property
    def kind(self) -> type:
        if isinstance(self.default, bool):
            return bool
        if isinstance(self.default, int):
            return int
        if isinstance(self.default, float):
            return float
        if isinstance(self.default, str):
            return str
        return list

    def with_default(self, default: Any) -> "ParamSpec":
        return ParamSpec(self.name, default, self.description, self.min, self.max, self.choices,
                         self.read_only, self.length)


def check_value(spec: ParamSpec, value: Any) -> str | None:
    """None if `value` is acceptable for `spec`, else the reason (one line)."""
    k = spec.kind
    if k is bool:
        if not isinstance(value, bool):
            return f"{spec.name}: must be true or false, got {value!r}"
        return None
    if k in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{spec.name}: must be a number, got {value!r}"
        if k is int and not isinstance(value, int):
            return f"{spec.name}: must be an integer, got {value!r}"
        if not math.isfinite(float(value)):
            return f"{spec.name}: must be finite, got {value!r}"
        if spec.min is not None and value < spec.min:
            return f"{spec.name}: must be >= {spec.min:g}, got {value:g}"
        if spec.max is not None and value > spec.max:
            return f"{spec.name}: must be <= {spec.max:g}, got {value:g}"
        return None
    if k is str:
        if not isinstance(value, str):
            return f"{spec.name}: must be a string, got {value!r}"
        if spec.choices is not None and value not in spec.choices:
            return f"{spec.name}: must be one of {', '.join(spec.choices)}, got {value!r}"
        return None
    # double array
    try:
        vals = [float(v) for v in value]
    except (TypeError, ValueError):
        return f"{spec.name}: must be a list of numbers, got {value!r}"
    if spec.length is not None and len(vals) != spec.length:
        return f"{spec.name}: must have {spec.length} numbers, got {len(vals)}"
    if not all(math.isfinite(v) for v in vals):
        return f"{spec.name}: must hold finite numbers, got {list(value)!r}"
    for v in vals:
        if spec.min is not None and v < spec.min:
            return f"{spec.name}: every value must be >= {spec.min:g}, got {v:g}"
        if spec.max is not None and v > spec.max:
            return f"{spec.name}: every value must be <= {spec.max:g}, got {v:g}"
    return None


class Settings:
    """Base of a node's frozen settings (``settings_type``): one field per ParamSpec row, each
    value checked by ``check_value``; double arrays are tuples."""

    SPECS: ClassVar[tuple[ParamSpec, ...]] = ()

    @classmethod
    def from_params(cls, values: dict[str, Any]) -> Any:
        """The settings of a full name -> value table (InputError: the first bad value)."""
        fields = {}
        for s in cls.SPECS:
            v = plain(values.get(s.name, s.default))
            why = check_value(s, v)
            if why:
                raise InputError(why)
            fields[s.name] = tuple(float(x) for x in v) if s.kind is list else v
        return cls(**fields)

    def replace(self, changes: dict[str, Any]) -> Any:
        """These settings with `changes` (names not in the table are ignored), checked."""
        return self.from_params({**self.as_dict(), **changes})

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def changed(self, other: "Settings") -> set[str]:
        """Names whose value differs in `other`."""
        return {k for k, v in self.as_dict().items() if getattr(other, k) != v}


def settings_type(name: str, specs: Iterable[ParamSpec]) -> type:
    """A frozen dataclass `name` (a Settings) with one field per spec row, in table order."""
    specs = tuple(specs)
    kinds = {list: tuple}
    return dataclasses.make_dataclass(
        name, [(s.name, kinds.get(s.kind, s.kind)) for s in specs], bases=(Settings,),
        frozen=True, namespace={"SPECS": specs})


def descriptor(spec: ParamSpec) -> Any:
    from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                    ParameterType)

    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
             list: ParameterType.PARAMETER_DOUBLE_ARRAY}
    text = spec.description
    if spec.choices:
        text += f" One of: {', '.join(spec.choices)}."
    d = ParameterDescriptor(name=spec.name, type=types[spec.kind], description=text,
                            read_only=spec.read_only)
    if spec.kind is float and spec.min is not None and spec.max is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.min),
                                                     to_value=float(spec.max), step=0.0)]
    elif spec.kind is int and spec.min is not None and spec.max is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.min), to_value=int(spec.max), step=1)]
    else:
        lim = []
        if spec.min is not None:
            lim.append(f">= {spec.min:g}")
        if spec.max is not None:
            lim.append(f"<= {spec.max:g}")
        if spec.length is not None:
            lim.append(f"{spec.length} values")
        if lim:
            d.additional_constraints = ", ".join(lim)
    return d


def declare_all(node: Any, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every parameter; return name -> value (overrides from the command line or a
    params file already applied by rclpy)."""
    out = {}
    for s in specs:
        default = [float(v) for v in s.default] if s.kind is list else s.default
        p = node.declare_parameter(s.name, default, descriptor(s))
        out[s.name] = p.value
    return out


def by_name(specs: Sequence[ParamSpec]) -> dict[str, ParamSpec]:
    return {s.name: s for s in specs}


def plain(value: Any) -> Any:
    """rclpy parameter values (array.array for double arrays) as plain Python values."""
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value
