"""tests/plugins/faulty_strategy.py's plugin whose robot ``fail_robot``
returns None from tick ``fail_tick`` on (a step without its ``return``), by
``module:Class``: ``none_strategy:ReturnsNone`` with tests/plugins on the path."""
from __future__ import annotations

from faulty_strategy import Faulty


class ReturnsNone(Faulty):
    def step(self, sense, inbox):
        out = super().step(sense, inbox)      # "raise" is not its mode: ``fail_robot`` only
        if self.id == self.own.fail_robot and sense.tick >= self.own.fail_tick:
            return None
        return out
