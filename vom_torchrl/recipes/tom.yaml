# TOM: NOM plus the VAE embedding of the playing opponent's trajectory so far (thesis 5.3.2).
#   vom train --config recipes/tom.yaml opponent_model=runs/models/speaker_listener-vae.safetensors
base: nom.yaml
variant: tom
# opponent_model (default null) is required: a model trained on this task and pool, of the vae kind
