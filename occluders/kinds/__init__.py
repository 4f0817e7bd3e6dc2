"""The occluder kinds: the geometric ones (:mod:`.geometric`), object segments (:mod:`.objects`)
and people pasted over people (:mod:`.people`).

The compiled kernels of :class:`~occluders.Objects` (``_segment_kernels``) have a numpy twin,
``_segment_kernels_numpy``, that gives the same results bit for bit.
"""
