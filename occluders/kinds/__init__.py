"""The occluder kinds: the geometric ones (:mod:`.geometric`) and object segments (:mod:`.objects`).

The compiled kernels of :class:`~occluders.Objects` (``_segment_kernels``) have a numpy twin,
``_segment_kernels_numpy``, that gives the same results bit for bit.
"""
