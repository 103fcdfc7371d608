"""A claim's verdict as a value (issue 30): its status, and its parts, each
with its own status, effect, 95 % interval, sample size and text. The claim
functions return a ``Verdict``; markdown is written from it at the edge
(``fidelity.fidelity_markdown``) and tests read its fields, never its prose.

A part "holds" when the effect has the claimed direction (or size) and is
significant, is "not shown" when the data cannot tell, and "does not hold"
when they contradict it. A claim takes its worst part's status, so every
verdict can fail.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Optional

from subcdm.orchestrator.reports.rows import method_of, profile_of, scenario_of
from subcdm.orchestrator.reports.stats import ALPHA

HOLDS, NOT_SHOWN, FAILS, NOT_MEASURED = "holds", "not shown", "does not hold", "not measured"
STATUSES = (HOLDS, NOT_SHOWN, FAILS, NOT_MEASURED)
ORDER = {HOLDS: 0, NOT_SHOWN: 1, FAILS: 2}
NAN = math.nan


@dataclass(frozen=True)
class Part:
    """One tested statement of a claim. ``key`` names it for readers and tests
    (e.g. "distributed/fault-rate"); effect, lo and hi are in the unit its text
    gives (a fraction for relative changes and proportions)."""
    key: str
    status: str
    text: str
    effect: float = NAN
    lo: float = NAN
    hi: float = NAN
    n: int = 0
    p: float = NAN


@dataclass
class Verdict:
    key: str
    status: str
    text: str                     # the verdict sentence, its status first
    parts: tuple = ()
    measured: str = "-"
    detail: list = field(default_factory=list)
    indicative: str = ""          # why the runs are too few for a firm verdict, or ""
    numbers: dict = field(default_factory=dict)   # claim-specific figures, for readers
    name: str = ""
    statement: str = ""

    def part(self, key: str) -> Part:
        for p in self.parts:
            if p.key == key:
                return p
        raise KeyError(f"{self.key}: no part {key!r} (has {', '.join(p.key for p in self.parts)})")

    def statuses(self) -> dict:
        return {p.key: p.status for p in self.parts}


class Parts:
    """Collects a claim's parts and makes its verdict."""

    def __init__(self):
        self.items = []

    def add(self, key: str, status: str, text: str, effect=NAN, lo=NAN, hi=NAN, n=0, p=NAN):
        assert status in ORDER, status
        self.items.append(Part(key, status, text, float(effect), float(lo), float(hi), int(n),
                               float(p)))

    def direction(self, key, effect, significant, want_up, text, lo=NAN, hi=NAN, p=NAN, **kw):
        """The claimed sign and significant: holds. Significantly the other way:
        does not hold, i.e. the 95 % interval ``lo``-``hi`` wholly on the other
        side of 0, or, for a part without an interval (a trend), the claimed
        direction's one-sided ``p`` above 1 - ALPHA (the other tail below
        ALPHA). Anything else, the claimed sign without significance, no effect
        or the other sign within the noise, is not shown: a point estimate of
        the wrong sign whose interval reaches the claimed side does not
        contradict the claim (issue 30's audit: "does not hold when they
        contradict it")."""
        right = effect > 0 if want_up else effect < 0
        if not (math.isnan(lo) or math.isnan(hi)):
            against = hi < 0 if want_up else lo > 0
        else:
            against = not math.isnan(p) and p > 1.0 - ALPHA
        status = HOLDS if right and significant else FAILS if against else NOT_SHOWN
        self.add(key, status, text, effect=effect, lo=lo, hi=hi, p=p, **kw)

    def verdict(self, key, measured="-", detail=None, indicative="", holds_text=None,
                numbers=None) -> Verdict:
        if not self.items:
            return not_measured(key, "no part could be tested on these rows")
        worst = max((p.status for p in self.items), key=ORDER.get)
        if worst == HOLDS:
            text = HOLDS + ": " + (holds_text or "every part, each significant (one-sided "
                                   "p < 0.05)")
        else:
            text = f"{worst}: " + "; ".join(p.text for p in self.items if p.status == worst)
        if indicative:
            text += f"; indicative only: {indicative}"
        return Verdict(key, worst, text, tuple(self.items), measured, list(detail or []),
                       indicative, dict(numbers or {}))


def not_measured(key: str, why: str, detail=None) -> Verdict:
    return Verdict(key, NOT_MEASURED, f"{NOT_MEASURED}: {why}", (), "-", list(detail or []))


# ------------------------------------------------------- rows judged together

class MixedRows(ValueError):
    """Rows a verdict cannot judge together."""


def _cell(row) -> str:
    cfg = row.get("config") or {}
    point = {k: v for k, v in (row.get("point") or {}).items()
             if k not in ("max_time", "scenario")}
    return json.dumps([point, scenario_of(row), row.get("seed"),
                       (cfg.get("decision") or {}).get("min_time_s") or 0], sort_keys=True,
                      default=str)


def cap_of(row) -> Optional[float]:
    return (row.get("config") or {}).get("max_time")


def check_judgeable(rows, what: str = "fidelity") -> None:
    """MixedRows if the rows mix what one verdict must not pool: two decision
    methods (the DMMD runs would silently stand in for the DMVD ones of the
    same seeds), two parameter profiles, or one cell and seed run under two
    time caps (the same run counted twice, decided and not)."""
    rows = list(rows)
    methods = sorted({method_of(r) for r in rows})
    if len(methods) > 1:
        raise MixedRows(f"{what}: the rows mix decision methods ({', '.join(methods)}); a "
                        "verdict judges one method's runs (select them, as `subcdm report` does)")
    profiles = sorted({profile_of(r) for r in rows})
    if len(profiles) > 1:
        raise MixedRows(f"{what}: the rows mix parameter profiles ({', '.join(profiles)}); a "
                        "verdict judges one profile's runs (fidelity.md has a column per profile)")
    caps = {}
    for r in rows:
        caps.setdefault(_cell(r), set()).add(cap_of(r))
    twice = [c for c, v in caps.items() if len(v) > 1]
    if twice:
        point, scenario, seed, _ = json.loads(twice[0])
        values = ", ".join(f"{v:g} s" for v in sorted(caps[twice[0]], key=float))
        raise MixedRows(f"{what}: {len(twice)} run(s) appear under two time caps (e.g. "
                        f"{point.get('strategy')}, {scenario}, black {point.get('black')}, seed "
                        f"{seed}: {values}); judge each cap apart (`split_reruns`)")


def split_reruns(rows):
    """(rows, reruns): a run of one cell and seed stored under two time caps
    (docs/sweep/long-cap.jsonl beside the sweep it reruns) is judged at the
    shortest cap, the protocol of its sweep; the longer caps' rows are its
    reruns, shown apart (``fidelity.cap_section``)."""
    by = {}
    for r in rows:
        by.setdefault((profile_of(r), method_of(r), _cell(r)), []).append(r)
    keep, reruns = [], []
    for group in by.values():
        low = min(float(cap_of(r) or 0) for r in group)
        for r in group:
            (keep if float(cap_of(r) or 0) == low else reruns).append(r)
    return keep, reruns
