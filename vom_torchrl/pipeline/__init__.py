"""The main job, ``vom run TASK``: pool -> dataset -> opponent models -> variants -> evaluation -> report."""
