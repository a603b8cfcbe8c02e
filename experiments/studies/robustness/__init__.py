"""The robustness suite's methods and sizes, shared by its options (`experiments.studies.robustness.study`)
and its trials (`experiments.studies.robustness.families`); this module imports nothing."""

METHODS = ("gr/pid", "gr/pid+ekf", "gr/graceful", "gr/ppo", "cl/pid")
DEFAULT_N = 16  # trials per family: the whole suite in about 10 minutes on 2 jobs here
QUICK_N = 2  # trials per family with --quick (CI)
