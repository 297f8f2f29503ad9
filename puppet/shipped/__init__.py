"""The files facepuppet ships: mappings, the default capture and faces, as package resources.

In the repository they live in the top-level ``mappings/`` and ``data/`` folders; this package reaches them
through links of the same names, so the wheel, an editable install and a plain checkout load them the same way
(``importlib.resources``; see :mod:`puppet.resources`).
"""
