"""Committed results: a finished ``vom run`` folder's small outputs under ``results/RECIPE/TASK/``
(:mod:`.collect`), read back and checked (:mod:`.read`), and the tables the docs show, generated
from those files (:mod:`.tables`, :mod:`.doc_blocks`) so that no number is typed by hand."""
