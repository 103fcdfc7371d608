"""What a config value may be, declared on the dataclass field it constrains
(stdlib only).

A field of a config section is written with one of these instead of a bare
default, e.g. ``drop: float = probability(0.0)`` or ``s_max: int =
integer(30, high=S_MAX)``; the constraint rides in the field's metadata, where
``subcdm.core.config`` reads it when a key is set (a file, a scenario, a flag,
an API keyword or a sweep axis). A new field cannot miss its check: the config
refuses, at import, a section with a field that declares none (tests/test_constraints.py).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Optional

KEY = "subcdm.constraint"       # the metadata key of a field's Constraint


@dataclass(frozen=True)
class Constraint:
    # "int", "float", "bool", "str", "strategy", "robot-id"; "sections": a
    # table of plugin sections, each checked by its own Params
    kind: str
    low: Optional[float] = None    # the least value (numbers)
    high: Optional[float] = None   # the largest value (numbers)
    above_low: bool = False        # strictly greater than ``low`` (a size, a divisor)
    choices: tuple = ()            # the values a string may take (empty: any)

    def check(self, value: Any) -> Any:
        """The value as stored (an int where a float is due becomes a float),
        or a ValueError saying what is wrong (the caller names the key and the
        file)."""
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise ValueError(f"expected true or false, got {value!r}")
        elif self.kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"expected an integer, got {value!r}")
            if self.low is not None and value < self.low:
                raise ValueError(f"must be >= {self.low}, got {value}")
            if self.high is not None and value > self.high:
                raise ValueError(f"must be <= {self.high}, got {value}")
        elif self.kind == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"expected a number, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                raise ValueError(f"must be a finite number, got {value}")
            if self.low is not None and value < self.low:
                raise ValueError(f"must be a non-negative number, got {value}" if self.low == 0
                                 else f"must be >= {self.low:g}, got {value}")
            if self.above_low and value == self.low:
                raise ValueError(f"must be greater than {self.low:g}, got {value}")
            if self.high is not None and value > self.high:
                raise ValueError(f"must be in [{self.low:g}, {self.high:g}], got {value}")
        elif self.kind in ("str", "strategy"):
            if not isinstance(value, str):
                raise ValueError(f"expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ValueError(f"{value!r} is not one of {', '.join(self.choices)}")
        elif self.kind == "robot-id":
            if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                      or value < 0):
                raise ValueError(f"expected a robot id (integer >= 0), got {value!r}")
        elif self.kind == "sections":
            raise AssertionError("plugin sections are checked one by one, each by its "
                                 "strategy's Params (core/config.py _strategy_section)")
        else:
            raise AssertionError(f"unknown constraint kind {self.kind!r}")
        return value


def _declared(default, constraint: Constraint):
    if isinstance(default, (dict, list, set)):
        raise TypeError("a constrained field's default is a plain value")
    return dataclasses.field(default=default, metadata={KEY: constraint})


def integer(default: int, low: int = 1, high: Optional[int] = None):
    """A whole number >= ``low`` (1 unless said: a count of robots, ticks,
    slots), and <= ``high`` if given."""
    return _declared(default, Constraint("int", low=low, high=high))


def count(default: int):
    """A whole number >= 0 (0 may mean "none" or "off")."""
    return integer(default, low=0)


def non_negative(default: float):
    """A finite number >= 0 (a time or a share where 0 is allowed)."""
    return _declared(default, Constraint("float", low=0.0))


def positive(default: float):
    """A finite number > 0: a size, a mass or a divisor (0 crashed pymunk,
    the floor or the clock)."""
    return _declared(default, Constraint("float", low=0.0, above_low=True))


def probability(default: float):
    """A finite number in [0, 1]."""
    return _declared(default, Constraint("float", low=0.0, high=1.0))


def signed(default: float):
    """A finite number of either sign (a negative one says "off")."""
    return _declared(default, Constraint("float"))


def flag(default: bool):
    return _declared(default, Constraint("bool"))


def one_of(default: str, choices: tuple):
    """A string among ``choices``."""
    if default not in choices:
        raise ValueError(f"default {default!r} is not one of {choices}")
    return _declared(default, Constraint("str", choices=tuple(choices)))


def strategy_name(default: str):
    """A strategy's name: a built-in, an installed plugin or module:Class
    (resolved by core/strategies.py when it is set)."""
    return _declared(default, Constraint("strategy"))


def robot_id(default: Optional[int] = None):
    """None (drawn from the seed) or a robot id >= 0 (below ``robots``:
    checked with the whole config)."""
    return _declared(default, Constraint("robot-id"))


def sections():
    """A strategy name -> its [strategy.<name>] keys: each section is checked
    against that strategy's own Params (core/config.py)."""
    return dataclasses.field(default_factory=dict, hash=False,
                             metadata={KEY: Constraint("sections")})


def constraint_of(f: dataclasses.Field) -> Optional[Constraint]:
    """The constraint a field declares, or None."""
    return f.metadata.get(KEY)


def undeclared(cls) -> list:
    """The fields of a dataclass that hold a value (not a nested section)
    but declare no constraint: what the config could not check."""
    out = []
    for f in dataclasses.fields(cls):
        if constraint_of(f) is not None:
            continue
        if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(
                f.default_factory):
            continue           # a nested section: its own fields are declared
        out.append(f.name)
    return out
