"""The opponents' side of training: MADDPG pools pretrained on the training loop (``maddpg``),
their acceptance and reports (``report``), and the hand-written reference learners' returns
against a pool (``references``). It sits above ``training/``; the pools it writes are read by
``opponents/``, which knows no loop.
"""
