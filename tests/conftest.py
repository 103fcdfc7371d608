"""Helpers shared by the test files (imported as ``from conftest import ...``;
pytest puts this folder on ``sys.path``, as for proctable.py and deploy_support.py).

The fast tier: ``pytest -m "not slow"`` leaves out the tests marked ``slow``
(100-process emulator runs, statistical runs, containers, network namespaces,
zenohd, and the repeats of a case for another strategy or signal); every
module is still run (the processes' by the emulator tests it keeps). Measured
on the 2-core machine while two sweeps ran on it: ~570 tests in 110 s (load
average 4-5) to 142 s (load 6-7). Plain ``pytest`` (CI, ``.ci/run``) runs
everything.
"""
from __future__ import annotations

from subcdm.core.config import build
from subcdm.core.messages import Sense


def cfg_for(strategy="distributed", seed=5, robots=20, max_time=60.0, **extra):
    """The tests' usual run: ``robots`` robots, 44 % black, ``max_time`` s;
    ``extra``: any more of the config's sections or keys."""
    data = {"strategy": strategy, "robots": robots, "seed": seed, "black": 0.44,
            "max_time": max_time}
    data.update(extra)
    return build(data)


def measured(name, value):
    """Numbers the issues ask for, visible with ``pytest -s``."""
    print(f"\nMEASURED {name}: {value}")


def state_of(pid: int):
    """The state letter of /proc/PID/stat (R, S, T, Z, ...), None once gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


# -- controllers: scripted senses (tests/test_controller_*.py) ------------------
TR = 10  # ticks per second
WHITE = (1.0, 1.0, 1.0, 1.0)
BLACK = (0.0, 0.0, 0.0, 0.0)
NO_OBSTACLE = (0.0,) * 24


def sense(tick=0, ground=WHITE, proximity=NO_OBSTACLE):
    return Sense(tick, ground, proximity)


def within(observed, expected, sigma, k=4.0):
    """``observed`` within k sigma of ``expected``: statistical checks fail
    only when the behaviour is wrong, not by bad luck."""
    return abs(observed - expected) <= k * sigma


def into_dissemination(d, ticks: int):
    """Put a Dmvd (agent/controllers/dmvd.py) into dissemination for ``ticks`` ticks."""
    d.remaining = 1
    assert d.step(d.opinion, [])
    d.remaining = ticks
