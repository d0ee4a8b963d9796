# The thesis's protocol with the departures that measurement chose, each on its own line below
# (docs/replication.md, "The tuned recipe's search"): the networks, pools, budget (1M frames) and
# every other key are recipes/thesis.yaml's.
#   vom run TASK --config recipes/thesis_tuned.yaml out=runs/thesis_tuned/TASK "arms=[nom,oracle_id]"
# Measured and not taken (at equal wall clock, on spread): updates per frame 1/8 and 1/2, the
# recurrent actor and critics (on speaker-listener too), lr_actor 1e-3, batch 1,024 alone and at
# gamma 0.9 (NOM within 2 s.e. of gamma 0.9 alone: results/tuned_search/spread/gamma_0.9_batch_1024),
# gamma 0.8 (the same: results/tuned_search/spread/gamma_0.8) and the Gumbel temperature annealed
# from 1 to 0.5 (no change: results/tuned_search/spread/gamma_0.9_gumbel_anneal).
# Pending: lr_actor 1e-3 lifts predator-prey's NOM from -18.11 to -11.78 on this recipe
# (results/tuned_search/predator_prey/gamma_0.9_lr_actor_1e-3); the other tasks' cells decide it.
base: thesis.yaml

train:
  # table 5.2: 0.99. On spread, 0.9 lifts NOM from -31.77 to -28.55 and oracle-id from -31.85 to
  # -28.71 (results/tuned_search/spread/gamma_0.9; 0.95 gains less); on double speaker-listener it
  # opens the gap that 0.99 leaves closed: oracle-id - NOM +3.18 +- 0.82 against +0.65 +- 1.91
  # (results/tuned_search/double_speaker_listener/gamma_0.9)
  gamma: 0.9
