"""SPAR core: simulator, perception, model, HITL losses, retraining and vehicle links.

Nothing here imports from ``server`` or ``storage``.
"""
