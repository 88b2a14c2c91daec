"""Learning: the paper's protocol (:mod:`.runner`) on an :mod:`.experiment`, its evaluators,
conditions, checkpoints and executors (serial, worker processes, Ray).

Imports the task, the backends (by name, through the plugin registry), the controllers and the
learners; nothing that reads or writes a run directory's results (that is :mod:`lccfw.analysis`).
"""
