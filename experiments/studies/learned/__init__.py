"""The default trial sets of the learned-policy study, named once for its command
(`experiments.studies.learned.command`) and its trials (`experiments.studies.learned.study`); this
module imports nothing."""

DEFAULT_SETS = ("paper", "hard", "worn")  # robustness (17 families x 16 draws) on request
