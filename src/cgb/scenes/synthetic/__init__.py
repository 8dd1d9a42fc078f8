"""Synthetic changing rooms written in the 3RScan layout.

``shapes`` builds meshes, ``furniture`` and ``props`` the objects,
``layout`` and ``rooms`` place them in a room, ``changes`` moves, removes
and adds objects for each rescan, ``realism`` makes each scan its own
reconstruction, and ``generator`` turns it all into scans and a root on disk
(the same seed gives identical bytes): ``generator.generate_root``.
"""
