"""The world: arena, floor, pymunk physics, sensors and the radio medium.

Nothing here speaks Zenoh except ``node.py`` and ``gate_node.py``.
"""
