"""Layer 5, the runs: the main job (``main_job.py``) in simulation (``simulated_run.py``) or
scripted (``scripted_run.py``), its reports and plots, the Table III suite and the
robustness runs."""
