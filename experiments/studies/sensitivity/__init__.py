"""The files of the sensitivity study, named once for its command (`experiments.studies.sensitivity.command`)
and its tables (`experiments.studies.sensitivity.study`); this module imports nothing."""

SENSITIVITY_CSV, SENSITIVITY_MD, SENSITIVITY_JSON = "sensitivity.csv", "sensitivity.md", "sensitivity.json"
