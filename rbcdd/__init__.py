"""rbcdd: rule-based closed-door detection in RGB-D point clouds.

The stages live one per module (``align``, ``normals``, ``segment``, ``planes``, ``extents``,
``rules``) and are composed by :mod:`rbcdd.pipeline`; :func:`detect` is the one-call entry.
"""

__version__ = "0.3.4"
