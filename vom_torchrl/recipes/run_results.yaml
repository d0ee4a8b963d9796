# The results run for the note and the README: every task against its five-member scripted pool,
# TOM vs Grover vs inference vs NOM vs random over three seeds, at the quick start's learner
# settings and budget (recipes/run_quick.yaml comments every key):
#   vom run TASK --config recipes/run_results.yaml out=runs/results/TASK
# Add the inference-input ablation (figure 5.5) with
#   arms=[random,nom,tom,grover,inference,inference_oa,inference_o,inference_ar]
base: run_quick.yaml
pool: scripted
arms: [random, nom, tom, grover, inference]
