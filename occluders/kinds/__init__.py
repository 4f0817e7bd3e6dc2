"""The occluder kinds: geometric shapes, object segments and people pasted over people.

The geometric kinds are in :mod:`.geometric`, object segments in :mod:`.objects`, people in
:mod:`.people`.

The compiled kernels of :class:`~occluders.Objects` (``_segment_kernels``) have a numpy twin,
``_segment_kernels_numpy``, that gives the same results bit for bit.
"""
