"""The robot: everything that would run on a real foot-bot.

Imports stdlib only (and zenoh in ``node.py``); never world/ or orchestrator/.
"""
