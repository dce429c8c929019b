# crowd-pinn-simulate: the forward solver on a scenario (data=synthetic, data=illustration or a
# hidden_* set); writes the data set to +out=DIR (+snapshot_every=S, +plot_times=[...]).
defaults:
  - data: synthetic
  - _self_

debug: false

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
