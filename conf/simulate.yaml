# crowd-pinn-simulate: the forward solver on a scenario (data=synthetic, data=illustration or a
# hidden_* set); writes the data set to +out=DIR (+snapshot_every=S, +plot_times=[...]).
defaults:
  - data: synthetic
  - paths: default
  - hydra: default
  - _self_

debug: false

