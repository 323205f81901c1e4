"""Layer 2, learning: numpy/scipy only, no Drake. Demonstration logs, the three
constraint learners, the task extension, the constraint-guided MDP, features, MaxEnt IRL,
value iteration and assistance generation. Entry points: ``learn_task_model`` and
``extend_task_model`` in ``tcirl_drake.learning.model``."""
