"""``vom sweep SWEEP.yaml``: a grid or an Optuna study over pipeline (and ``train.*``) keys, every
trial a ``vom run`` pipeline on the pipeline's executor, one CSV row per finished trial."""
