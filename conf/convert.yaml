# crowd-pinn-convert: measured trajectories (data=hermes_corridor or data=hermes_bottleneck) to a
# data-set directory at +out=DIR.
defaults:
  - data: hermes_corridor
  - paths: default
  - hydra: default
  - _self_

debug: false

