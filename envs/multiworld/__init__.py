"""Multiworld-style Sawyer tasks (Pusher, Door, PickUp; Suppl. E.2) on Meta-World v3.

Modules: ``base`` (shared env class, renderer, raw backend), ``pusher``, ``door``,
``pickup``. Nothing here imports Meta-World until an env is constructed.
"""
