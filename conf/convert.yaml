# crowd-pinn-convert: measured trajectories (data=hermes_corridor or data=hermes_bottleneck) to a
# data-set directory at +out=DIR.
defaults:
  - data: hermes_corridor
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
