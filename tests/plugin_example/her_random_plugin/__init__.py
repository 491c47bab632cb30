"""A workbench plug-in: the method ``her_random`` (``method.py``) and the task
``her_random_plugin/PickAndMoveHigh-v0`` (``task.py``), each registered by its entry point."""
