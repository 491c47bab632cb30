"""The workbench dashboard (viser): browse MLflow's task runs, replay recorded rollouts in the
task's MuJoCo scene, inspect HERLASE's search trees, compare success curves.

``workbench dashboard`` starts it (:func:`dashboard.app.serve`).
"""
