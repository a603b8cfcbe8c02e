"""A scan policy by imitation of the GR + PID expert (``cartdock imitate``), one module per job:
`config` (ImitateConfig, light: the command's --help reads it), `demos` (expert-labelled episodes and
their Minari dataset), `dagger` (behaviour cloning, DAgger, the saved policy) and `command` (the CLI).

    cartdock imitate --out results/imitate [--export controllers/policies/scan_imitation]
"""
