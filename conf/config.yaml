# crowd_pinn: the reference identification of (alpha, c) (crowd-pinn-train with no overrides).
defaults:
  - data: synthetic
  - model: mlp
  - optimizer: adam
  - sampler: uniform
  - noise: none
  - observe: full
  - loss: fixed
  - trainer: default
  - tracking: sqlite
  - diagnosis: default
  - _self_
  - experiment: null
  - hparams_search: null

# the unknown parameters: initial values and the declared extra effects (physics.EFFECTS)
identify:
  init: {alpha: 0.5, c: 0.5}   # effect parameters start from the effect's default unless given here
  effects: []                  # e.g. [pressure]; names: physics.EFFECTS
  constants: {}                # values for the effects' constants, e.g. {gamma: 2.0}
  train_constants: []          # constants to train with the rest, e.g. [gamma]

debug: false

hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, data.path, data.cache_dir, trainer.progress, trainer.threads]
  callbacks:
    mlflow_setup:
      _target_: crowd_pinn.tracking.MlflowSetupCallback
      tracking_uri: ${tracking.uri}
      experiment: ${tracking.experiment}
