"""The engine: the degree contract, parameters, fills, layouts, the controller and policies.

Every kind is built on these modules: :mod:`.occlusion` (the result, boxes and the degree's
definition), :mod:`.params` (parameter checks), :mod:`.fill` (what covered pixels become),
:mod:`.layout` (shapes sized by one scale), :mod:`.search` and :mod:`.control` (the search for
that scale, and the per-image controller),
:mod:`.occluder` (the base class and the registry of kinds) and :mod:`.policy` (random
application, mixtures, and names turned into occluders).
"""
