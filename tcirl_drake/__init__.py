"""tcirl-drake: task constraint-guided inverse reinforcement learning (TC-IRL) for
human-robot collaborative assembly, in a Drake simulation of an ABB YuMi workcell.

Layers (see README): ``task`` (vocabulary) -> ``learning`` (numpy/scipy only) ->
``systems`` (Drake LeafSystems) -> station and scenarios -> command line.
"""

__version__ = "0.1.0"
