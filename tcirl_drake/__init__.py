"""tcirl-drake: task constraint-guided inverse reinforcement learning (TC-IRL) for
human-robot collaborative assembly, in a Drake simulation of an ABB YuMi workcell.

Layers (see README), each depending only on those before it: ``task`` (vocabulary) ->
``learning`` (numpy/scipy only) -> ``models`` (our Drake model files) and ``systems``
(Drake LeafSystems) -> ``workcell`` (scenarios, the station, the simulation) -> ``runs``
and ``viewer`` -> ``cli``.
"""

__version__ = "0.1.0"
