# The shipped arms of `vom run`: each is the pipeline's `train:` changed by these TrainConfig keys.
# `arms: [...]` picks from here; a recipe's `define_arms: {NAME: {...}}` adds arms or replaces these.
random: {variant: random}
nom: {variant: nom}
oracle_id: {variant: oracle_id}
tom: {variant: tom}
# one embedding per opponent agent, pooled by attention (tasks with several opponents)
tom_attention: {variant: tom_attention}
grover: {variant: grover}
inference: {variant: inference}
# the inference replay started with random-learner episodes (not the thesis's protocol)
inference_warm:
  variant: inference
  variant_settings: {inference: {warm_start_episodes: 10000, warm_start_updates: 10000}}
# the critics read the VAE embedding, as TOM's do (training only; not the thesis's algorithm 2)
inference_vae_critics:
  variant: inference
  variant_settings: {inference: {critic_input: embedding, target_network: false}}
# both: the critics read the VAE embedding and the replay starts with random-learner episodes
inference_vae_critics_warm:
  variant: inference
  variant_settings:
    inference: {critic_input: embedding, target_network: false, warm_start_episodes: 10000, warm_start_updates: 10000}
# the ablation of figure 5.5: what the inference network reads
inference_oa: {variant: inference, variant_settings: {inference: {inputs: [observation, action]}}}
inference_o: {variant: inference, variant_settings: {inference: {inputs: [observation]}}}
inference_ar: {variant: inference, variant_settings: {inference: {inputs: [action, reward]}}}
# a local encoder trained end to end, no pretrained model (the thesis's future work 2)
liam: {variant: liam}
# LIAM's encoder with the observation decoder only: on speaker-listener it then learns the speaker's
# goal, where the action term holds the heard symbol alone (docs/results.md, "What the local encoder learns")
liam_obs: {variant: liam, variant_settings: {liam: {action_weight: 0.0}}}
one_step: {variant: one_step}
# the same with the policy's gradient reaching the encoder too (detach_embedding: false): the critics'
# and the actor's losses train it beside the reconstruction
liam_policy_grad: {variant: liam, variant_settings: {liam: {detach_embedding: false}}}
liam_obs_policy_grad: {variant: liam, variant_settings: {liam: {action_weight: 0.0, detach_embedding: false}}}
one_step_policy_grad: {variant: one_step, variant_settings: {one_step: {detach_embedding: false}}}
