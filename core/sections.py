"""The strategies' entry points, the built-ins among them, and the config
sections the built-ins own (stdlib only: core/params.py's ControllerParams
reads them, and core/strategies.py, which checks and runs strategies, builds
on them). Nothing here names a strategy: the built-ins are this
distribution's own entry points of the group."""
from __future__ import annotations

import importlib
from importlib import metadata

GROUP = "subcdm.strategies"
DISTRIBUTION = "subcdm"       # its own entry points of GROUP are the built-ins


class StrategyError(ValueError):
    """A strategy that cannot be found, imported or built, or breaks the contract."""


def _own_entry_points() -> dict:
    """name -> module:Class of the entry points this distribution registers
    (pyproject.toml): the built-in strategies. Read from the installed
    metadata, so nothing here names them."""
    out = {}
    for ep in metadata.entry_points(group=GROUP):
        dist = getattr(ep, "dist", None)
        if dist is not None and (dist.metadata["Name"] or "").lower() == DISTRIBUTION:
            out[ep.name] = ep.value
    return out


BUILTIN_REFS = _own_entry_points()
BUILTIN = tuple(BUILTIN_REFS)


def _load_ref(name: str, ref: str):
    module, _, attr = ref.partition(":")
    if not module or not attr:
        raise StrategyError(f"strategy {name!r}: expected module:Class, got {ref!r}")
    try:
        obj = importlib.import_module(module)
    except Exception as exc:
        raise StrategyError(f"strategy {name!r}: cannot import module {module!r} "
                            f"({type(exc).__name__}: {exc})") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise StrategyError(f"strategy {name!r}: module {module!r} has no "
                                f"{attr!r}") from None
    return obj


_builtin = None               # name -> class of the built-ins, loaded once


def builtin_classes() -> dict:
    """The built-in strategies' classes (loaded from their entry points once)."""
    global _builtin
    if _builtin is None:
        _builtin = {name: _load_ref(name, ref) for name, ref in BUILTIN_REFS.items()}
    return _builtin


def _sections() -> dict:
    """Config section -> (its Params class, the built-in owning it): the
    sections every config has (CONFIG_SECTION of a built-in)."""
    out = {}
    for name, cls in builtin_classes().items():
        section = getattr(cls, "CONFIG_SECTION", None)
        if section is not None:
            out[section] = (cls.Params, name)
    return out


def default_name() -> str:
    """The strategy a config that names none runs: the built-in whose class
    says ``DEFAULT = True`` (exactly one)."""
    found = [name for name, cls in builtin_classes().items() if getattr(cls, "DEFAULT", False)]
    if len(found) != 1:
        raise StrategyError(f"expected one built-in strategy with DEFAULT = True, got {found}")
    return found[0]


def section_owners() -> dict:
    """Config section -> the built-in class that owns it."""
    return {section: builtin_classes()[owner] for section, (_, owner) in _sections().items()}


def section_names() -> tuple:
    return tuple(_sections())


def section_params(section: str):
    """The Params class of a strategy's config section; ValueError if none."""
    got = _sections().get(section)
    if got is None:
        raise ValueError(f"no strategy has a config section {section!r} "
                         f"(sections: {', '.join(_sections()) or 'none'})")
    return got[0]


def section_defaults() -> dict:
    """Section -> its Params with every default (a new dict)."""
    return {section: cls() for section, (cls, _) in _sections().items()}


def section_profiles(profile: str) -> dict:
    """Section -> {key: value} a profile sets in it (the owners' PROFILES)."""
    out = {}
    for section, (_, owner) in _sections().items():
        values = (getattr(builtin_classes()[owner], "PROFILES", None) or {}).get(profile)
        if values:
            out[section] = dict(values)
    return out
