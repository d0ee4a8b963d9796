# Inference: acts on samples of q(z | o, a_{t-1}, r_{t-1}); the actor update reads the VAE embedding.
# The inference network trains beside TD3 with KL(q || p) (eq. 4.11) on whole episodes.
#   vom train --config recipes/inference.yaml opponent_model=PATH variant_settings.inference.inputs=[observation]
base: tom.yaml
variant: inference
variant_settings:         # the variant's own keys: variants/, InferenceSettings
  inference:
    inputs: [observation, action, reward]  # the ablation of figure 5.5 changes this line
    actor_input: embedding  # what the actor update reads: embedding (thesis 4.5) | inference
    critic_input: inference  # what the critics read: inference (algorithm 2) | embedding (as TOM's do)
    depth: 4              # thesis table 5.2: input layer, LSTM, hidden layer, (loc, scale) head
    width: 200
    target_network: true  # critics read z ~ q_psi recomputed on sampled episodes, z' ~ q_psi' (algorithm 2)
    lr: 1.0e-4            # thesis table 5.2
    grad_clip: 0.2
    batch_episodes: null  # whole episodes per inference update; null: batch_size // 25
    update_every: 1       # one inference update per this many policy updates
    # The run's own replay (6,000 episodes at 150k frames) is memorised rather than generalised
    # from (docs/design.md); the replay therefore starts with random-learner episodes against the
    # pool, trained on before the first frame. 0 and 0: the thesis's protocol.
    warm_start_episodes: 10000  # a multiple of num_envs
    warm_start_updates: 10000
