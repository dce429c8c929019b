# crowd-pinn-train: the reference identification of (alpha, c) (crowd-pinn-train with no overrides).
# diagnose.yaml builds on it; simulate.yaml and convert.yaml stand alone. The groups are shared.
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
  - paths: default
  - hydra: default
  - _self_
  - experiment: null
  - hparams_search: null

# the unknown parameters: initial values and the declared extra effects (model/effects.py: EFFECTS)
identify:
  init: {alpha: 0.5, c: 0.5}   # effect parameters start from the effect's default unless given here
  effects: []                  # e.g. [pressure]; names: crowd_pinn.model.EFFECTS
  constants: {}                # values for the effects' constants, e.g. {gamma: 2.0}
  train_constants: []          # constants to train with the rest, e.g. [gamma]

debug: false
# what crowd-pinn-train returns to a sweeper (Optuna minimizes it): rel_error_sum (eps_alpha + eps_c
# + ...), heldout_rmse_sum, rel_error_<param> or heldout_rmse_<rho|vx|vy>. null: rel_error_sum where
# the truth is known, else heldout_rmse_sum. A metric the run cannot compute is refused before training.
optimized_metric: null

hydra:
  help:
    app_name: crowd_pinn
    template: |-
      crowd_pinn: identify (alpha, c) of the Bellomo-Dogbe crowd model with a PINN.

      Commands, each with its config (conf/<command>.yaml) over these groups: crowd-pinn-train (fit),
      crowd-pinn-diagnose (train.yaml + the diagnosis group), crowd-pinn-simulate (+out=DIR),
      crowd-pinn-convert (+out=DIR); crowd-pinn-report has its own --help.

      Usage: crowd-pinn-train [-m] [KEY=VALUE ...] [GROUP=OPTION ...]

      Config groups (GROUP=OPTION):
      $APP_CONFIG_GROUPS
      Main options:
        trainer.iterations=15000  trainer.seed=0  trainer.max_wall_s=null  trainer.resume=PATH
        optimizer.lr=1e-3  model.depth=3  model.width=64  sampler.n_collocation=1024
        noise.level=0.01 (with noise=gaussian)  data.path=DIR (with data=dataset)
        optimized_metric=null  tracking.uri=sqlite:///ABS/mlflow.db  hydra.run.dir=DIR
      Quote values with spaces or non-ASCII characters: "data.path='/home/me/my data'".
      Your own configs: --config-dir DIR (its groups join the shipped ones).
      -m runs a sweep (e.g. -m experiment=collocation); --cfg job prints the composed config.

      More: README.md of the crowd_pinn repository; Hydra's own flags: --hydra-help.
  job:
    config:
      override_dirname:
        exclude_keys: [hydra.run.dir, hydra.sweep.dir, data.path, data.cache_dir, trainer.progress, trainer.figures,
                       trainer.threads,
                       tracking.uri, tracking.experiment]
  callbacks:
    mlflow_setup:
      _target_: crowd_pinn.tracking.store.MlflowSetupCallback
      tracking_uri: ${tracking.uri}
      experiment: ${tracking.experiment}
